// Starts the Swagger UI of /docs on the service's own OpenAPI schema. A file of its own (not an
// inline script), so the page keeps the service's Content-Security-Policy "script-src 'self'".
window.ui = SwaggerUIBundle({
  url: '/openapi.json',
  dom_id: '#swagger-ui',
  deepLinking: true,
  presets: [SwaggerUIBundle.presets.apis, SwaggerUIBundle.SwaggerUIStandalonePreset],
  layout: 'BaseLayout',
});

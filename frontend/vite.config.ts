/// <reference types="vitest/config" />
import { defineConfig } from 'vite';
import react from '@vitejs/plugin-react';
import { fileURLToPath } from 'node:url';
import { readFileSync } from 'node:fs';
import { createRequire } from 'node:module';
import type { Plugin } from 'vite';

const here = fileURLToPath(new URL('.', import.meta.url));
// The service (chaincal serve) serves the built wizard from backend/chaincal/static at "/".
// During development, `npm run dev` proxies /api to a service on CHAINCAL_API (default :8000),
// with the wizard's own Origin rewritten to the service's (docs/wizard.md, development).
const api = process.env.CHAINCAL_API ?? 'http://127.0.0.1:8000';

/** Swagger UI's files from the swagger-ui-dist package into the build (swagger/), so the service's
 * /docs page works offline (no CDN); frontend/public/swagger/init.js starts it. */
function swaggerUi(): Plugin {
  const dist = createRequire(import.meta.url).resolve('swagger-ui-dist/package.json').replace(/package\.json$/, '');
  return {
    name: 'chaincal-swagger-ui',
    apply: 'build',
    generateBundle() {
      for (const f of ['swagger-ui-bundle.js', 'swagger-ui.css']) {
        this.emitFile({ type: 'asset', fileName: `swagger/${f}`, source: readFileSync(dist + f) });
      }
    },
  };
}

export default defineConfig({
  root: here,
  base: '/',
  plugins: [react(), swaggerUi()],
  build: {
    outDir: fileURLToPath(new URL('../backend/chaincal/static', import.meta.url)),
    emptyOutDir: true,
    assetsInlineLimit: 0,
    sourcemap: false,
    chunkSizeWarningLimit: 800,
  },
  server: {
    proxy: {
      '/api': {
        target: api,
        changeOrigin: true,
        // The service refuses state-changing browser requests from another origin than its own.
        // A request from the wizard served by this dev server carries the dev server's origin:
        // it is rewritten to the service's, so that saving works; any other origin (another
        // site in the same browser) is passed on unchanged and refused by the service.
        configure: (proxy) => {
          proxy.on('proxyReq', (proxyReq, req) => {
            const origin = req.headers.origin;
            if (origin && req.headers.host && origin.toLowerCase() === `http://${req.headers.host}`.toLowerCase()) {
              proxyReq.setHeader('origin', new URL(api).origin);
            }
          });
        },
      },
      '/openapi.json': api,
    },
  },
  test: {
    root: here,
    include: ['src/**/*.test.{ts,tsx}'],
    environment: 'jsdom',
    globals: false,
  },
});

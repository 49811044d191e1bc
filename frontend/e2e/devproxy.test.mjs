// `npm run dev` can save: the Vite dev server's /api proxy (frontend/vite.config.ts) in front of a
// real chaincal service. A state-changing request from the wizard served by the dev server (its
// Origin is the dev server's) is accepted; one from another site is still refused (403).
import assert from 'node:assert/strict';
import { join } from 'node:path';
import { after, before, test } from 'node:test';
import { createServer } from 'vite';
import { ROOT, freePort, startService } from './harness.mjs';

let svc;
let dev;
let devBase;

before(async () => {
  svc = await startService();
  process.env.CHAINCAL_API = svc.base;
  const port = await freePort();
  dev = await createServer({ configFile: join(ROOT, 'frontend/vite.config.ts'), logLevel: 'silent',
    server: { port, strictPort: true, host: '127.0.0.1' } });
  await dev.listen();
  devBase = `http://127.0.0.1:${port}`;
});

after(async () => {
  await dev?.close();
  await svc?.stop();
});

const post = (origin) => fetch(`${devBase}/api/robots`, {
  method: 'POST',
  headers: { 'content-type': 'application/json', origin, 'sec-fetch-site': 'same-origin' },
  body: JSON.stringify({ name: `dev ${origin}`, reflector_rcs: [1, 2, 3] }),
});

test('a write from the wizard on the dev server is saved through the proxy', async () => {
  const r = await post(devBase);
  assert.equal(r.status, 201, await r.text());
  const robots = await (await fetch(`${svc.base}/api/robots`)).json();
  assert.ok(robots.some((x) => x.name === `dev ${devBase}`), 'stored in the service');
});

test('a write from another site through the dev server is still refused', async () => {
  const r = await post('http://evil.example');
  assert.equal(r.status, 403);
  const body = await r.json();
  assert.match(body.detail.message, /another site/);
  assert.equal(body.detail.field, 'origin');
});

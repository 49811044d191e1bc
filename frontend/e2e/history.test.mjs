// End-to-end: the sessions list of a store with 121 sessions pages 50 rows at a time, at 1024×768
// and 768×1024, against a real `chaincal serve` in Debian's Chromium. The first page shows the 50
// newest sessions; "Show 50 more" appends the next 50, then the last 21, and goes; the rows are
// the service's own order; every request the page makes for the list asks for one page (50 + 1
// rows to know whether more follow, by before_id), and a state filter is sent to the server.
import assert from 'node:assert/strict';
import { join } from 'node:path';
import { after, before, test } from 'node:test';
import { ensureDir, launchBrowser, SCREENSHOTS, simulate, startService, tempDir, zipBundle } from './harness.mjs';

const N_REVISIONS = 120;
let svc;
let br;
let computedId;

const api = async (path, init) => {
  const r = await fetch(`${svc.base}${path}`, init);
  assert.ok(r.ok, `${path}: HTTP ${r.status} ${await r.clone().text()}`);
  return r.json();
};

before(async () => {
  svc = await startService();
  br = await launchBrowser();
  const dir = join(tempDir('chaincal-history-'), 'bundle');
  simulate(dir, { scale: 0.25, captures: 1 });
  const form = new FormData();
  form.append('file', new Blob([await zipBundle(dir)]), 'bundle.zip');
  const first = (await api('/api/bundles', { method: 'POST', body: form })).session_id;
  for (let k = 0; k < N_REVISIONS; k++) await api(`/api/sessions/${first}/revisions`, { method: 'POST' });
  computedId = first;
  const job = await api(`/api/sessions/${first}/run`, { method: 'POST' });
  for (let t = 0; t < 600; t++) {
    const j = await api(`/api/jobs/${job.job_id}`);
    if (j.state === 'succeeded' || j.state === 'failed') {
      assert.equal(j.state, 'succeeded');
      break;
    }
    await new Promise((r) => setTimeout(r, 250));
  }
});

after(async () => {
  await br?.close();
  await svc?.stop();
});

for (const vp of [{ width: 1024, height: 768 }, { width: 768, height: 1024 }]) {
  test(`the sessions list pages 50 rows at a time at ${vp.width}×${vp.height}`, { timeout: 300_000 }, async () => {
    const all = (await api('/api/sessions?limit=1000')).map((r) => r.id);
    assert.equal(all.length, N_REVISIONS + 1);
    const ctx = await br.browser.newContext({ viewport: vp });
    const page = await ctx.newPage();
    const errors = [];
    page.on('pageerror', (e) => errors.push(String(e)));
    const asked = [];
    page.on('request', (req) => {
      const u = new URL(req.url());
      if (u.pathname === '/api/sessions' && req.method() === 'GET') asked.push(u.searchParams);
    });
    const tid = (id) => page.getByTestId(id);
    const shown = () => page.locator('[data-testid^=session-row-]').evaluateAll((els) => els.map((e) => Number(e.dataset.testid.slice('session-row-'.length))));

    await page.goto(`${svc.base}/#/`);
    await tid('sessions-table').waitFor();
    await tid('sessions-more').waitFor();
    assert.deepEqual(await shown(), all.slice(0, 50));
    assert.match(await tid('sessions-count').textContent(), /^50 sessions shown/);
    const box = await tid('sessions-more').boundingBox();
    assert.ok(box.height >= 43.5 && box.width >= 43.5, `More button ${box.width}×${box.height}`);
    assert.ok(await page.evaluate(() => document.scrollingElement.scrollWidth <= window.innerWidth + 1), 'no horizontal scrolling');
    ensureDir(SCREENSHOTS);
    await page.screenshot({ path: join(SCREENSHOTS, `30-sessions-paged-${vp.width}x${vp.height}.png`) });

    await tid('sessions-more').click();
    await page.waitForFunction(() => document.querySelectorAll('[data-testid^=session-row-]').length === 100);
    assert.deepEqual(await shown(), all.slice(0, 100));
    await tid('sessions-more').click();
    await page.waitForFunction((n) => document.querySelectorAll('[data-testid^=session-row-]').length === n, N_REVISIONS + 1);
    assert.deepEqual(await shown(), all);
    assert.equal(await tid('sessions-more').count(), 0, 'no More after the last page');

    // The state filter runs on the server: one computed session among 121.
    await tid('filter-state').selectOption('computed');
    await page.waitForFunction(() => document.querySelectorAll('[data-testid^=session-row-]').length === 1);
    assert.deepEqual(await shown(), [computedId]);
    assert.equal(await tid('sessions-more').count(), 0);

    assert.ok(asked.length >= 4, `list requests: ${asked.length}`);
    for (const q of asked) assert.equal(q.get('limit'), '51', `asked ${q}`);
    assert.deepEqual(asked.slice(0, 3).map((q) => q.get('before_id')), [null, String(all[49]), String(all[99])]);
    assert.equal(asked.at(-1).get('state'), 'computed');
    assert.deepEqual(errors, []);
    await ctx.close();
  });
}

// End-to-end: a lost connection during an upload, at 1024×768 and 768×1024, against a real
// `chaincal serve` in Debian's Chromium. The tablet's requests to the service are cut off (the
// chain request and the health check fail as with a dead server or network): the page names the
// file that was not stored and offers Retry; the message goes as soon as the service answers
// again; Retry stores the file once. When the service had stored the file before the answer was
// lost, Retry does not store it a second time.
import assert from 'node:assert/strict';
import { join } from 'node:path';
import { after, before, test } from 'node:test';
import { VIEWPORTS, startCell, stopCell } from './harness.mjs';

let cell;
before(async () => {
  cell = await startCell('chaincal-e2e-connection-', { scene: 'A', seed: 1, scale: 0.25, captures: 1, imagesPerLink: 2 });
});
after(() => stopCell(cell));

const linkImages = async (sid, plates) => (await cell.api(`/api/sessions/${sid}`)).object.chain.filter((c) => c.plates[0] === plates[0] && c.plates[1] === plates[1]);

for (const vp of VIEWPORTS) {
  const label = `${vp.width}x${vp.height}`;

  test(`a lost connection names the file, offers Retry without a duplicate, and the message goes when the service answers (${label})`, { timeout: 400_000 }, async () => {
    const { api } = cell;
    const form = new FormData();
    form.append('file', new Blob([cell.zip]), 'bundle.zip');
    const sid = (await api('/api/bundles', { method: 'POST', body: form })).session_id;
    const link0 = (await api(`/api/sessions/${sid}`)).object.chain[0];
    const plates = link0.plates;
    const [, second] = await linkImages(sid, plates);
    assert.ok(second, 'the link has two images');
    await api(`/api/sessions/${sid}/chain/${second.index}?expected_id=${second.id}`, { method: 'DELETE' });
    const file = join(cell.dir, second.filename);
    const name = second.filename.split('/').pop();
    const ctx = await cell.br.browser.newContext({ viewport: vp, hasTouch: true });
    const page = await ctx.newPage();
    page.setDefaultTimeout(Number(process.env.E2E_TIMEOUT_MS ?? 60_000));
    const tid = (id) => page.getByTestId(id);
    await page.goto(`${cell.svc.base}/#/s/${sid}/1`);
    await tid('link-0-stored').waitFor();
    // The service is out of reach: every request fails as with a dead server, except what
    // `pass(route)` lets through (it answers true when it has handled the request).
    const down = async (pass = async () => false) => {
      await page.route('**/api/**', async (r) => {
        if (!(await pass(r))) await r.abort('internetdisconnected');
      });
    };
    const up = () => page.unroute('**/api/**');

    // 1. The request never reaches the service.
    await down();
    await tid('link-0-add').setInputFiles(file);
    await tid('connection-lost').waitFor();
    assert.match(await tid('connection-lost').textContent(), new RegExp(`Not stored: ${name.replace('.', '\\.')}`));
    assert.match(await tid('link-0-error').textContent(), new RegExp(`${name.replace('.', '\\.')} was not stored: the connection to the service was lost`));
    await tid('link-0-retry').waitFor();
    assert.equal((await linkImages(sid, plates)).length, 1);
    await page.waitForTimeout(3500); // two health checks without an answer: the message stays
    assert.equal(await tid('connection-lost').count(), 1);
    await up();
    await page.waitForFunction(() => !document.querySelector('[data-testid=connection-lost]'));
    await tid('link-0-retry').click();
    await tid('link-0-img-1-stored').waitFor();
    assert.equal((await linkImages(sid, plates)).length, 2);
    assert.equal(await tid('link-0-retry').count(), 0);
    assert.equal(await tid('link-0-error').count(), 0);

    // 2. The service stores the image, but its answer is lost.
    await tid('link-0-img-1-remove').click();
    await page.waitForFunction(() => !document.querySelector('[data-testid=link-0-img-1-image]'));
    assert.equal((await linkImages(sid, plates)).length, 1);
    await down(async (r) => {
      const req = r.request();
      if (req.method() !== 'POST') return false;
      if (req.url().endsWith('/api/images')) {
        await r.continue();
        return true;
      }
      if (/\/api\/sessions\/\d+\/chain$/.test(req.url())) await r.fetch(); // stored; the answer is lost
      return false;
    });
    await tid('link-0-add').setInputFiles(file);
    await tid('connection-lost').waitFor();
    await tid('link-0-retry').waitFor();
    assert.equal((await linkImages(sid, plates)).length, 2, 'the service stored it');
    await up();
    await page.waitForFunction(() => !document.querySelector('[data-testid=connection-lost]'));
    await tid('link-0-retry').click();
    await page.waitForFunction((n) => document.querySelector('[data-testid=notice]')?.textContent.includes(`${n} had reached the service`), name);
    assert.equal((await linkImages(sid, plates)).length, 2, 'Retry stored no duplicate');
    await tid('link-0-img-1-stored').waitFor();
    assert.equal(await tid('link-0-img-2-image').count(), 0);
    await ctx.close();
  });
}

// End-to-end: several images per chain link, at 1024×768 and 768×1024, against a real
// `chaincal serve` in Debian's Chromium. A 3-capture, 2-images-per-link bundle shows every image
// of each link and the count per link in the graph; one image is removed and added again from the
// tablet; a third image of link 1 that lacks P0 (another link's image) is flagged "left out", the
// link stays usable, and the run succeeds with a chain.images warning naming that image.
import assert from 'node:assert/strict';
import { join } from 'node:path';
import { after, before, test } from 'node:test';
import { VIEWPORTS, startCell, stopCell } from './harness.mjs';

let svc;
let br;
let bundleDir;
let bundle;
let zip;
let api;


let cell;
before(async () => {
  cell = await startCell('chaincal-e2e-chainimages-', { scene: 'A', seed: 1, scale: 0.25, captures: 3, imagesPerLink: 2 });
  ({ svc, br, dir: bundleDir, bundle, zip, api } = cell);
});
after(() => stopCell(cell));

const base = (f) => f.split('/').pop();

for (const vp of VIEWPORTS) {
  test(`every image of each link is shown, added, removed; a bad extra one is left out (${vp.width}x${vp.height})`, { timeout: 400_000 }, async () => {
    assert.equal(bundle.chain.length, 4);
    const form = new FormData();
    form.append('file', new Blob([zip]), 'bundle.zip');
    const sid = (await api('/api/bundles', { method: 'POST', body: form })).session_id;
    const ctx = await br.browser.newContext({ viewport: vp, hasTouch: true });
    const page = await ctx.newPage();
    page.setDefaultTimeout(Number(process.env.E2E_TIMEOUT_MS ?? 60_000));
    const tid = (id) => page.getByTestId(id);
    const files = async (i) => page.locator(`[data-testid=link-${i}] [data-testid$=-image]`).evaluateAll((es) => es.map((e) => e.dataset.file));
    await page.goto(`${svc.base}/#/s/${sid}/1`);
    await tid('link-1-img-1-image').waitFor();
    // Every stored image, per link, in the stored order; the graph counts them.
    const byLink = (pl) => bundle.chain.filter((c) => c.plates.join() === pl.join()).map((c) => base(c.image));
    assert.deepEqual(await files(0), byLink(['P0', 'P1']));
    assert.deepEqual(await files(1), byLink(['P1', 'P2']));
    for (const i of [0, 1]) assert.equal(await tid(`chain-graph-link-${i}`).getAttribute('data-count'), '2');
    assert.match(await tid('chain-graph').textContent(), /2 images/);
    // Remove link 1's second image, then add it again from the tablet.
    const second = byLink(['P0', 'P1'])[1];
    await tid('link-0-img-1-remove').click();
    await page.waitForFunction(() => !document.querySelector('[data-testid=link-0-img-1-image]'));
    assert.equal((await api(`/api/sessions/${sid}`)).object.chain.length, 3);
    assert.equal(await tid('chain-graph-link-0').getAttribute('data-count'), '1');
    await tid('link-0-add').setInputFiles(join(bundleDir, 'chain', second));
    await page.locator('[data-testid=link-0-img-1-ok], [data-testid=link-0-img-1-flag-weak]').first().waitFor();
    assert.equal(await tid('chain-graph-link-0').getAttribute('data-count'), '2');
    const chain = (await api(`/api/sessions/${sid}`)).object.chain;
    assert.equal(chain.filter((c) => c.plates.join() === 'P0,P1').length, 2);
    // A third image of link 1 that shows P1 and P2 only: flagged, left out, the link still usable.
    const wrong = byLink(['P1', 'P2'])[0];
    await tid('link-0-add').setInputFiles(join(bundleDir, 'chain', wrong));
    await tid('link-0-img-2-left-out').waitFor();
    await tid('link-0-img-2-flag-missing').waitFor();
    assert.equal(await tid('chain-graph-link-0').getAttribute('data-status'), 'weak');
    assert.equal(await tid('chain-graph-link-0').getAttribute('data-count'), '3');
    assert.equal(await tid('step-chain').getAttribute('data-done'), 'true');
    // The next step opens at its top, not at this step's scroll position.
    await page.evaluate(() => window.scrollTo(0, document.body.scrollHeight));
    assert.ok(await page.evaluate(() => window.scrollY) > 200);
    await tid('nav-next').click();
    await tid('screen-nests').waitFor();
    await page.waitForFunction(() => window.scrollY === 0);
    // The run goes on without it and names it in a warning.
    await tid('step-capture').click();
    await tid('screen-capture').waitFor();
    await tid('run-button').click();
    for (let k = 0; k < 600; k++) {
      const jobs = await api(`/api/jobs?session_id=${sid}`);
      if (jobs.length && jobs.every((j) => j.state === 'succeeded' || j.state === 'failed')) {
        assert.deepEqual(jobs.map((j) => [j.state, j.error?.message ?? null]), [['succeeded', null]]);
        break;
      }
      await new Promise((r) => setTimeout(r, 250));
    }
    const res = await api(`/api/sessions/${sid}/result`);
    const warn = res.checks.filter((c) => c.id === 'chain.images');
    assert.equal(warn.length, 1);
    assert.equal(warn[0].status, 'warn');
    assert.ok(warn[0].message.includes(wrong) && /left out: plate P0 not found/.test(warn[0].message), warn[0].message);
    await ctx.close();
  });
}

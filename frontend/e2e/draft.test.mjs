// End-to-end: a reload shows this tablet's draft, and says so, at 1024×768 and 768×1024, against
// a real `chaincal serve` in Debian's Chromium. A nest's tracker reading is changed and not saved;
// after a reload the page shows the edited value and names it as an edit of this tablet; "Discard
// my edits" shows what the service holds, also after the next reload.
import assert from 'node:assert/strict';
import { after, before, test } from 'node:test';
import { VIEWPORTS, startCell, stopCell } from './harness.mjs';

let cell;
before(async () => {
  cell = await startCell('chaincal-e2e-draft-', { scene: 'A', seed: 1, scale: 0.25, captures: 1 });
});
after(() => stopCell(cell));

for (const vp of VIEWPORTS) {
  const label = `${vp.width}x${vp.height}`;

  test(`reload shows the local draft and offers to discard it (${label})`, { timeout: 300_000 }, async () => {
    const form = new FormData();
    form.append('file', new Blob([cell.zip]), 'bundle.zip');
    const sid = (await cell.api('/api/bundles', { method: 'POST', body: form })).session_id;
    const nest = Object.keys(cell.bundle.nests_in_reference_plate)[0];
    const ctx = await cell.br.browser.newContext({ viewport: vp, hasTouch: true });
    const page = await ctx.newPage();
    page.setDefaultTimeout(Number(process.env.E2E_TIMEOUT_MS ?? 60_000));
    const tid = (id) => page.getByTestId(id);
    await page.goto(`${cell.svc.base}/#/s/${sid}/2`);
    const x = tid(`tracker-${nest}-x`);
    await x.waitFor();
    await page.waitForFunction((id) => document.querySelector(`[data-testid=${id}]`)?.value !== '', `tracker-${nest}-x`);
    const stored = await x.inputValue();
    assert.equal(await tid('draft-notice').count(), 0, 'a first visit shows what is stored');
    const edited = String(Number(stored) + 12.5);
    await x.fill(edited);
    await page.reload();
    await x.waitFor();
    await tid('draft-notice').waitFor();
    assert.equal(await x.inputValue(), edited, 'the reload shows the draft');
    assert.match(await tid('draft-notice').textContent(), new RegExp(`not yet stored: tracker readings of nests ${nest}`));
    await tid('discard-edits').click();
    await page.waitForFunction(() => !document.querySelector('[data-testid=draft-notice]'));
    assert.equal(Number(await x.inputValue()), Number(stored));
    assert.match(await tid('notice').textContent(), /the page shows what the service holds/);
    await page.reload();
    await x.waitFor();
    await page.waitForFunction((id) => document.querySelector(`[data-testid=${id}]`)?.value !== '', `tracker-${nest}-x`);
    assert.equal(Number(await x.inputValue()), Number(stored));
    assert.equal(await tid('draft-notice').count(), 0);
    await ctx.close();
  });
}

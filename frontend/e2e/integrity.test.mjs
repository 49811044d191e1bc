// End-to-end: the wizard never loses or misapplies stored inputs, at 1024×768 and 768×1024,
// against a real `chaincal serve` in Debian's Chromium. A replacement chain image the service
// refuses (the robot camera's image on an aux-camera link) leaves the stored image, and the page
// shows what the service holds; two tablets (two browser contexts) on one session: tablet B
// removes capture 1, tablet A, still showing the old list, removes and edits "capture 2": the
// service refuses (409), nothing else is removed, and A reloads with a message naming what
// changed.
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


async function importBundle() {
  const form = new FormData();
  form.append('file', new Blob([zip]), 'bundle.zip');
  return (await api('/api/bundles', { method: 'POST', body: form })).session_id;
}

async function openPage(viewport, hash) {
  const ctx = await br.browser.newContext({ viewport, hasTouch: true });
  const page = await ctx.newPage();
  page.setDefaultTimeout(Number(process.env.E2E_TIMEOUT_MS ?? 60_000));
  await page.goto(`${svc.base}/${hash}`);
  return { ctx, page, tid: (id) => page.getByTestId(id) };
}

let cell;
before(async () => {
  cell = await startCell('chaincal-e2e-integrity-', { scene: 'A', seed: 1, scale: 0.25, captures: 3 });
  ({ svc, br, dir: bundleDir, bundle, zip, api } = cell);
});
after(() => stopCell(cell));

for (const vp of VIEWPORTS) {
  const label = `${vp.width}x${vp.height}`;

  test(`a refused replacement keeps the stored chain image (${label})`, { timeout: 300_000 }, async () => {
    const sid = await importBundle();
    const before = (await api(`/api/sessions/${sid}`)).object.chain;
    const { ctx, page, tid } = await openPage(vp, `#/s/${sid}/1`);
    await tid('screen-chain').waitFor();
    await tid('link-1-stored').waitFor();
    // The robot camera's image (another size) in place of link 2's image, twice.
    for (let k = 0; k < 2; k++) {
      await tid('link-1-file').setInputFiles(join(bundleDir, bundle.captures[0].image));
      await page.waitForLoadState('networkidle');
      await tid('link-1-error').waitFor();
      assert.match(await tid('link-1-error').textContent(), /px but camera 'aux' is/);
    }
    const rows = (chain) => chain.map((c) => [c.id, c.index, c.image_id, c.filename, c.plates]);
    const after = (await api(`/api/sessions/${sid}`)).object.chain;
    assert.deepEqual(rows(after), rows(before), 'the service still holds the chain images it had');
    // The page shows what the service holds: link 2's stored image, its plates found.
    assert.equal(await tid('link-1-image').getAttribute('data-file'), before[1].filename.split('/').pop());
    await page.locator('[data-testid=link-1-ok], [data-testid=link-1-flag-weak]').first().waitFor();
    assert.equal(await tid('step-chain').getAttribute('data-done'), 'true');
    await ctx.close();
  });

  test(`two tablets: a stale removal or edit is refused and the list reloaded (${label})`, { timeout: 300_000 }, async () => {
    const sid = await importBundle();
    const caps = (await api(`/api/sessions/${sid}`)).captures;
    const names = caps.map((c) => c.filename.split('/').pop());
    const a = await openPage(vp, `#/s/${sid}/3`);
    const b = await openPage(vp, `#/s/${sid}/3`);
    for (const t of [a, b]) await t.tid('capture-2-stored').waitFor();
    // Tablet B removes capture 1.
    await b.tid('capture-0-remove').click();
    await b.page.waitForFunction(() => !document.querySelector('[data-testid=capture-2]'));
    assert.deepEqual((await api(`/api/sessions/${sid}`)).captures.map((c) => c.id), [caps[1].id, caps[2].id]);
    // Tablet A still shows three captures and removes "Capture 2 (02.png)".
    assert.ok((await a.tid('capture-1').textContent()).includes(names[1]));
    await a.tid('capture-1-remove').click();
    await a.tid('notice').waitFor();
    const msg = await a.tid('notice').textContent();
    assert.match(msg, new RegExp(`Not done: remove capture 2 \\(${names[1].replace('.', '\\.')}\\).*capture removed: ${names[0].replace('.', '\\.')}`), msg);
    // Nothing else was removed; A now shows what the service holds.
    const now = (await api(`/api/sessions/${sid}`)).captures;
    assert.deepEqual(now.map((c) => c.id), [caps[1].id, caps[2].id]);
    await a.page.waitForFunction(() => !document.querySelector('[data-testid=capture-2]'));
    assert.ok((await a.tid('capture-0').textContent()).includes(names[1]));
    // B edits the pose of (its) capture 1 = 02.png; A's stale view of it... A has reloaded, so
    // make A stale again: B removes 02.png, then A saves an edited pose of it.
    await b.tid('capture-0-remove').click();
    await b.page.waitForFunction(() => !document.querySelector('[data-testid=capture-1]'));
    await a.tid('capture-0-edit').click();
    await a.tid('capture-0-save-pose').click();
    await a.page.waitForFunction((n) => document.querySelector('[data-testid=notice]')?.textContent.includes(`capture removed: ${n}`), names[1]);
    assert.match(await a.tid('notice').textContent(), /Not done: save the pose of capture 1/);
    const last = (await api(`/api/sessions/${sid}`)).captures;
    assert.deepEqual(last.map((c) => [c.id, c.robot_pose]), [[caps[2].id, caps[2].robot_pose]]);
    await a.ctx.close();
    await b.ctx.close();
  });
}

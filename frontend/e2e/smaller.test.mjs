// End-to-end: the small things of the wizard, at 1024×768 and 768×1024, against a real
// `chaincal serve` in Debian's Chromium: a session that does not exist shows no stepper; the
// sessions list shows the result's σ; an evaluation without shots is "optional, skipped" (–), not
// a gap and not ✓; disabled fields look disabled; a refusal that quotes a route is said in words.
import assert from 'node:assert/strict';
import { after, before, test } from 'node:test';
import { VIEWPORTS, startCell, stopCell, waitJobs } from './harness.mjs';

let cell;
let sid;
before(async () => {
  cell = await startCell('chaincal-e2e-smaller-', { scene: 'A', seed: 1, scale: 0.25, captures: 3 });
  const form = new FormData();
  form.append('file', new Blob([cell.zip]), 'bundle.zip');
  sid = (await cell.api('/api/bundles', { method: 'POST', body: form })).session_id;
  await cell.api(`/api/sessions/${sid}/run`, { method: 'POST' });
  assert.equal((await waitJobs(cell.api, sid, 1))[0].state, 'succeeded');
});
after(() => stopCell(cell));

for (const vp of VIEWPORTS) {
  const label = `${vp.width}x${vp.height}`;

  test(`no stepper for an unknown session; σ in the list; evaluation skipped; disabled looks disabled; words, not routes (${label})`, { timeout: 300_000 }, async () => {
    const ctx = await cell.br.browser.newContext({ viewport: vp, hasTouch: true });
    const page = await ctx.newPage();
    page.setDefaultTimeout(Number(process.env.E2E_TIMEOUT_MS ?? 60_000));
    const tid = (id) => page.getByTestId(id);

    await page.goto(`${cell.svc.base}/#/s/9999/4`);
    await tid('load-error').waitFor();
    assert.equal(await tid('stepper').count(), 0, 'no stepper for a session the service does not know');
    await tid('back-to-list').waitFor();

    await page.goto(`${cell.svc.base}/#/`);
    await tid(`sigma-${sid}`).waitFor();
    const f = (await cell.api('/api/sessions')).find((r) => r.id === sid).figures;
    assert.ok(f.sigma_translation_mm, 'the result gives a sigma');
    const s = await tid(`sigma-${sid}`).textContent();
    assert.ok(s.includes(`σ ≤ ${Math.max(...f.sigma_translation_mm).toFixed(2)} mm`), s);

    await page.goto(`${cell.svc.base}/#/s/${sid}/4`);
    await tid('screen-evaluation').waitFor();
    await page.waitForFunction(() => document.querySelector('[data-testid=step-evaluation]')?.dataset.skipped === 'true');
    assert.equal(await tid('step-evaluation').locator('.num').textContent(), '–');
    assert.match(await tid('step-evaluation').getAttribute('aria-label'), /optional, skipped/);

    // Set-up of a stored session: the plate fields are disabled and look it.
    await page.goto(`${cell.svc.base}/#/s/${sid}/0`);
    await tid('setup-locked').waitFor();
    const style = (id) => page.getByTestId(id).evaluate((e) => { const c = getComputedStyle(e); return [c.backgroundColor, c.borderStyle]; });
    const plate = Object.keys(cell.bundle.plates)[0];
    const [disabledBg, disabledBorder] = await style(`plate-${plate}-sx`);
    const [enabledBg] = await style('robot-reflector-x');
    assert.notEqual(disabledBg, enabledBg, 'a disabled field has another background');
    assert.equal(disabledBorder, 'dashed');

    // A refusal quoting a route (running a finalised session's copy is fine; a result of a
    // session without one quotes POST .../run): said with the button's name.
    const bare = await cell.api('/api/sessions', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify({ robot_id: (await cell.api(`/api/sessions/${sid}`)).robot.id, object_id: (await cell.api(`/api/sessions/${sid}`)).object_id, cameras: {} }) });
    const words = await page.evaluate(async (id) => {
      const r = await fetch(`/api/sessions/${id}/result`);
      return { status: r.status, body: await r.json() };
    }, bare.id);
    assert.equal(words.status >= 400, true);
    const raw = JSON.stringify(words.body);
    await page.goto(`${cell.svc.base}/#/s/${bare.id}/5`);
    await tid('screen-result').waitFor();
    const pageText = await page.locator('main').textContent();
    assert.ok(!/(POST|GET|PUT) \/api\//.test(pageText), `the page quotes no route: ${pageText.slice(0, 400)} (service said ${raw})`);
    await ctx.close();
  });
}

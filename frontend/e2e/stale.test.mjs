// End-to-end: a result of other inputs, and a new revision after finalising, at 1024×768 and
// 768×1024 against a real `chaincal serve` in Debian's Chromium. After a run, a capture's yaw is
// corrected and another capture removed: the result page says the result is out of date and
// names the changes, the Result step is not ✓, Finalise is off (the service refuses it too, 409
// naming the changes) and *Run again* brings a current result that finalises. Then the Result page
// and the sessions list row offer *New revision*, which opens an editable copy.
import assert from 'node:assert/strict';
import { after, before, test } from 'node:test';
import { VIEWPORTS, startCell, stopCell, waitJobs as waitJobsOf } from './harness.mjs';

let svc;
let br;
let zip;
let api;

const json = (method, body) => ({ method, headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });

const waitJobs = (sid, n) => waitJobsOf(api, sid, n);

let cell;
before(async () => {
  cell = await startCell('chaincal-e2e-stale-', { scene: 'A', seed: 1, scale: 0.25, captures: 3 });
  ({ svc, br, zip, api } = cell);
});
after(() => stopCell(cell));

for (const vp of VIEWPORTS) {
  test(`a stale result says so and cannot be finalised; New revision after finalising (${vp.width}x${vp.height})`, { timeout: 400_000 }, async () => {
    const form = new FormData();
    form.append('file', new Blob([zip]), 'bundle.zip');
    const sid = (await api('/api/bundles', { method: 'POST', body: form })).session_id;
    await api(`/api/sessions/${sid}/run`, { method: 'POST' });
    assert.equal((await waitJobs(sid, 1))[0].state, 'succeeded');
    // Another tablet corrects capture 2's yaw and removes capture 3.
    const caps = (await api(`/api/sessions/${sid}`)).captures;
    const pose = Object.fromEntries(Object.entries(caps[1].robot_pose).filter(([, v]) => v !== null));
    pose.yaw_deg += 2;
    await api(`/api/sessions/${sid}/captures/1?expected_id=${caps[1].id}`, json('PATCH', { robot_pose: pose }));
    await api(`/api/sessions/${sid}/captures/2?expected_id=${caps[2].id}`, { method: 'DELETE' });

    const ctx = await br.browser.newContext({ viewport: vp, hasTouch: true });
    const page = await ctx.newPage();
    page.setDefaultTimeout(Number(process.env.E2E_TIMEOUT_MS ?? 60_000));
    const tid = (id) => page.getByTestId(id);
    await page.goto(`${svc.base}/#/s/${sid}/5`);
    await tid('result-stale').waitFor();
    const msg = await tid('result-stale').textContent();
    assert.match(msg, /computed from other inputs/);
    assert.match(msg, /captures: 3 then, 2 now/);
    assert.match(msg, /captures 2 \(robot\/02\.png\): robot_pose changed/);
    assert.match(await tid('step-result').getAttribute('title'), /run again: the result was computed from other inputs \(captures: 3 then, 2 now\)/);
    assert.ok(await tid('finalise').isDisabled());
    // The service refuses it too.
    const r = await fetch(`${svc.base}/api/sessions/${sid}/finalise`, json('POST', {}));
    assert.equal(r.status, 409);
    assert.deepEqual((await r.json()).detail.changes.slice(0, 1), ['captures: 3 then, 2 now']);
    // Run again: the result is current, Finalise on.
    await tid('stale-run-button').click();
    await waitJobs(sid, 2);
    await page.waitForFunction(() => !document.querySelector('[data-testid=result-stale]'));
    // (The 2° yaw makes captures.consistency fail: the step is not ✓ for that, no longer for staleness.)
    await page.waitForFunction(() => !document.querySelector('[data-testid=step-result]')?.title.includes('other inputs'));
    await tid('finalise').click();
    await tid('finalise-dialog').waitFor();
    if (await tid('override-reason').count()) await tid('override-reason').fill('test data with a failing check');
    await tid('finalise-dialog-confirm').click();
    await tid('finalised-badge').waitFor();
    // New revision on the Result page and in the sessions list row.
    await tid('result-new-revision-button').waitFor();
    await page.goto(`${svc.base}/#/`);
    await tid(`revise-${sid}`).click();
    await page.waitForFunction((old) => /#\/s\/\d+\/0/.test(location.hash) && !location.hash.startsWith(`#/s/${old}/`), sid);
    const newId = Number(page.url().match(/#\/s\/(\d+)/)[1]);
    const d = await api(`/api/sessions/${newId}`);
    assert.equal(d.parent_id, sid);
    assert.equal(d.finalised, null);
    assert.equal(d.captures.length, 2);
    await ctx.close();
  });
}

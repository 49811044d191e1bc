// End-to-end: set-up mistakes corrected on a session that is not finalised, at 1024×768 and
// 768×1024, against a real `chaincal serve` in Debian's Chromium. After a run, the operator
// corrects the lever arm and the robot camera's fx in the set-up step and stores them: the service
// holds the new values (a unit switch keeps the numbers, or converts them on request), the result says it was computed from other inputs and names them, and
// Finalise is off until the next run. The chain camera, which the calibration object's images were
// taken with, cannot be changed: the service's reason is shown.
import assert from 'node:assert/strict';
import { after, before, test } from 'node:test';
import { VIEWPORTS, startCell, stopCell, waitJobs } from './harness.mjs';

let cell;
before(async () => {
  cell = await startCell('chaincal-e2e-setupfix-', { scene: 'A', seed: 1, scale: 0.25, captures: 3 });
});
after(() => stopCell(cell));

for (const vp of VIEWPORTS) {
  const label = `${vp.width}x${vp.height}`;

  test(`a wrong lever arm or camera is corrected on a session that is not finalised; the result is then stale (${label})`, { timeout: 400_000 }, async () => {
    const { api } = cell;
    const form = new FormData();
    form.append('file', new Blob([cell.zip]), 'bundle.zip');
    const sid = (await api('/api/bundles', { method: 'POST', body: form })).session_id;
    await api(`/api/sessions/${sid}/run`, { method: 'POST' });
    assert.equal((await waitJobs(api, sid, 1))[0].state, 'succeeded');
    const before = await api(`/api/sessions/${sid}`);
    const ctx = await cell.br.browser.newContext({ viewport: vp, hasTouch: true });
    const page = await ctx.newPage();
    page.setDefaultTimeout(Number(process.env.E2E_TIMEOUT_MS ?? 60_000));
    const tid = (id) => page.getByTestId(id);
    await page.goto(`${cell.svc.base}/#/s/${sid}/0`);
    await tid('setup-locked').waitFor();
    assert.match(await tid('setup-locked').textContent(), /A wrong lever arm or camera can be corrected here/);
    await page.waitForFunction(() => document.querySelector('[data-testid=robot-reflector-x]')?.value !== '');

    // The lever arm: 4 mm more in x.
    const x = before.robot_detail.reflector_rcs[0] + 4;
    assert.ok(await tid('save-lever-arm').isDisabled(), 'nothing to store before a change');
    await tid('robot-reflector-x').fill(String(x));
    await tid('save-lever-arm').click();
    await tid('lever-arm-msg').waitFor();
    assert.match(await tid('lever-arm-msg').textContent(), /Stored: the lever arm\. The latest result was computed with the old value: run the calibration again/);
    let now = await api(`/api/sessions/${sid}`);
    assert.ok(Math.abs(now.robot_detail.reflector_rcs[0] - x) < 1e-9);
    assert.equal(now.robot.name, before.robot.name);
    // A unit switch keeps the numbers and offers to convert them: converted, nothing to store.
    await tid('robot-unit').selectOption('m');
    await tid('robot-unit-kept').waitFor();
    assert.equal(await tid('robot-reflector-x').inputValue(), String(x));
    assert.ok(await tid('save-lever-arm').isEnabled(), `${x} m is another lever arm`);
    await tid('robot-unit-convert').click();
    assert.equal(Number(await tid('robot-reflector-x').inputValue()), Number((x / 1000).toPrecision(12)));
    assert.ok(await tid('save-lever-arm').isDisabled(), 'the converted lever arm is the stored one');
    await tid('robot-unit').selectOption('mm');
    await tid('robot-unit-convert').click();

    // The robot camera's fx.
    const fx = before.cameras.robot.spec.K[0][0] + 2;
    await tid('camera-robot-fx').fill(String(fx));
    await tid('camera-robot-save').click();
    await tid('camera-robot-save-msg').waitFor();
    assert.match(await tid('camera-robot-save-msg').textContent(), /Stored: camera “robot”/);
    now = await api(`/api/sessions/${sid}`);
    assert.equal(now.cameras.robot.spec.K[0][0], fx);

    // The chain camera belongs to the calibration object: the refusal is shown, nothing changes.
    await tid('camera-aux-fx').fill(String(before.cameras.aux.spec.K[0][0] + 2));
    await tid('camera-aux-save').click();
    await tid('camera-aux-save-msg').waitFor();
    assert.match(await tid('camera-aux-save-msg').textContent(), /used by the calibration object/);
    assert.equal((await api(`/api/sessions/${sid}`)).cameras.aux.spec.K[0][0], before.cameras.aux.spec.K[0][0]);

    // The result is of other inputs, and says which.
    assert.ok(now.stale_inputs.length >= 2, JSON.stringify(now.stale_inputs));
    await page.goto(`${cell.svc.base}/#/s/${sid}/5`);
    await tid('result-stale').waitFor();
    const msg = await tid('result-stale').textContent();
    assert.match(msg, /computed from other inputs/);
    assert.match(msg, /robot/);
    assert.match(msg, /camera/);
    assert.ok(await tid('finalise').isDisabled());
    await ctx.close();
  });
}

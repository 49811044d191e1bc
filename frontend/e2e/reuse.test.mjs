// End-to-end: a new calibration that reuses a calibration object, at 1024×768 and 768×1024,
// against a real `chaincal serve` in Debian's Chromium. Choosing the object in the set-up step
// fills the session's camera of the object camera's name ("aux", the chain camera) with that
// camera; an edited copy is named before the session is created; the session created with it
// runs. A session whose "aux" camera has other intrinsics shows Run off, with the reason, instead
// of a 409 after the tap.
import assert from 'node:assert/strict';
import { after, before, test } from 'node:test';
import { VIEWPORTS, startCell, stopCell, waitJobs } from './harness.mjs';

const json = (method, body) => ({ method, headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });

let cell;
let api;
let first; // the imported session (its object is reused)
before(async () => {
  cell = await startCell('chaincal-e2e-reuse-', { scene: 'A', seed: 1, scale: 0.25, captures: 3 });
  api = cell.api;
  const form = new FormData();
  form.append('file', new Blob([cell.zip]), 'bundle.zip');
  const sid = (await api('/api/bundles', { method: 'POST', body: form })).session_id;
  first = await api(`/api/sessions/${sid}`);
});
after(() => stopCell(cell));

/** The imported session's captures, added to another session (the same stored images). */
async function addCaptures(sid) {
  for (const c of first.captures) {
    const pose = Object.fromEntries(Object.entries(c.robot_pose).filter(([, v]) => v !== null));
    await api(`/api/sessions/${sid}/captures`, json('POST', { image_id: c.image_id, camera: c.camera, plate: c.plate, robot_pose: pose, filename: c.filename }));
  }
}

for (const vp of VIEWPORTS) {
  const label = `${vp.width}x${vp.height}`;

  test(`reusing a calibration object: its camera by default, the session runs; other intrinsics turn Run off with the reason (${label})`, { timeout: 400_000 }, async () => {
    const bundleAux = cell.bundle.cameras.aux;
    const cameras = await api('/api/cameras');
    const robotCam = cameras.find((c) => c.name === 'robot');
    assert.ok(robotCam, 'the imported bundle stored its robot camera');
    const ctx = await cell.br.browser.newContext({ viewport: vp, hasTouch: true });
    const page = await ctx.newPage();
    page.setDefaultTimeout(Number(process.env.E2E_TIMEOUT_MS ?? 60_000));
    const tid = (id) => page.getByTestId(id);
    await page.goto(`${cell.svc.base}/#/new`);
    await tid('robot-select').selectOption(String(first.robot.id));
    await tid('object-select').selectOption(String(first.object_id));
    // The object's chain camera is the session's "aux" camera.
    await tid('object-reused').waitFor();
    assert.match(await tid('object-reused').textContent(), /its camera “aux”/);
    assert.equal(Number(await tid('camera-aux-fx').inputValue()), bundleAux.K[0][0]);
    assert.equal(Number(await tid('camera-aux-cy').inputValue()), bundleAux.K[1][2]);
    assert.equal(Number(await tid('camera-aux-width').inputValue()), bundleAux.width);
    assert.match(await tid('camera-aux-source').textContent(), new RegExp(`calibration object ${first.object_id}`));
    await tid('camera-robot-stored').selectOption(String(robotCam.id));
    // An edited aux camera is named before the session exists; choosing the object again fixes it.
    await tid('camera-aux-fx').fill(String(bundleAux.K[0][0] + 3));
    await tid('setup-missing').waitFor();
    assert.match(await tid('setup-missing').textContent(), new RegExp(`camera “aux” differs from the camera “aux” of calibration object ${first.object_id}`));
    assert.ok(await tid('create-session').isDisabled());
    await tid('object-select').selectOption('');
    await tid('object-select').selectOption(String(first.object_id));
    await page.waitForFunction(() => !document.querySelector('[data-testid=setup-missing]'));
    await tid('create-session').click();
    await page.waitForFunction(() => /#\/s\/\d+\/1/.test(location.hash));
    const sid = Number(page.url().match(/#\/s\/(\d+)/)[1]);
    const created = await api(`/api/sessions/${sid}`);
    assert.equal(created.object_id, first.object_id);
    await addCaptures(sid);
    assert.equal((await api(`/api/sessions/${sid}`)).completeness.complete, true);
    await page.goto(`${cell.svc.base}/#/s/${sid}/3`);
    await page.reload();
    await tid('capture-2-stored').waitFor();
    assert.equal(await tid('run-blocked').count(), 0);
    await tid('run-button').click();
    const jobs = await waitJobs(api, sid, 1);
    assert.equal(jobs[0].state, 'succeeded', JSON.stringify(jobs[0].error));

    // A session (made by another client) whose "aux" camera has another fx: Run is off, with why.
    const other = await api('/api/sessions', json('POST', {
      robot_id: first.robot.id, object_id: first.object_id,
      cameras: { aux: { ...bundleAux, K: [[bundleAux.K[0][0] + 5, 0, bundleAux.K[0][2]], bundleAux.K[1], bundleAux.K[2]] }, robot: { camera_id: robotCam.id } },
    }));
    await addCaptures(other.id);
    await page.goto(`${cell.svc.base}/#/s/${other.id}/3`);
    await tid('capture-2-stored').waitFor();
    await tid('run-blocked').waitFor();
    assert.match(await tid('run-blocked').textContent(), /camera 'aux' of the session differs from the calibration object's camera/);
    assert.ok(await tid('run-button').isDisabled());
    const r = await fetch(`${cell.svc.base}/api/sessions/${other.id}/run`, { method: 'POST' });
    assert.equal(r.status, 409, 'the service refuses the run the page turned off');
    await ctx.close();
  });
}

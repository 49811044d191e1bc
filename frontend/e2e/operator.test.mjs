// End-to-end (the operator scenario): the wizard as an operator's tool, against a real `chaincal serve` in
// Debian's Chromium. One operator scenario runs at 1024×768 and again at 768×1024, each on its own
// session imported from a simulated Scene A bundle (3 captures, 2 evaluation shots with images).
// Each problem of the issue is reproduced and the corrected behaviour asserted against the
// service's own answers: a wrong chain image names the link it belongs to and keeps its file name;
// the failed run it causes shows the service's message above the bottom bar and the audit says
// which job failed; a unit changed after saving says "not stored" (also after a reload) and the
// badge is not ✓; a metre value typed as mm is flagged before saving; no step label is cut;
// Back / Forward / reload land on the step; a double tap runs one job; a removed capture leaves a
// run on the remaining two; a stored pose is edited; shot pixels are typed and imported from CSV;
// the reference point's predicted pixel is marked; finalise asks for a confirmation; the audit
// trail and sessions list are in words and figures; a session whose object is frozen offers a
// *New revision*; on a revision, a capture 5° off shows its failing check on its card and
// finalising needs a reason. Screenshots at 768×1024 carry a `-portrait` suffix.
import assert from 'node:assert/strict';
import { copyFileSync, readFileSync, rmSync, statSync } from 'node:fs';
import { join } from 'node:path';
import { after, before, test } from 'node:test';
import { ensureDir, launchBrowser, ROOT, SCREENSHOTS, simulate, startService, tempDir, zipBundle } from './harness.mjs';

const DOCS = process.env.CHAINCAL_DOCS_IMG === '1';
let svc;
let br;
let page;
let bundleDir;
let bundle;
let bundleZip;
let truth;
let portrait = false; // the viewport of the scenario that is running
let pageErrors = [];

const tid = (id) => page.getByTestId(id);
const text = async (id) => (await tid(id).textContent()).trim();
async function api(path, init) {
  const r = await fetch(`${svc.base}${path}`, init);
  assert.ok(r.ok, `${path}: HTTP ${r.status} ${await r.clone().text()}`);
  return r.status === 204 ? null : r.json();
}
/** A screenshot `name.png` at 1024×768, `name-portrait.png` at 768×1024; `docs` names the
 *  docs/img file it refreshes with CHAINCAL_DOCS_IMG=1, per orientation. */
async function shot(name, docs = {}) {
  ensureDir(SCREENSHOTS);
  const path = join(SCREENSHOTS, `${name}${portrait ? '-portrait' : ''}.png`);
  await page.screenshot({ path });
  const docName = portrait ? docs.portrait : docs.landscape;
  if (DOCS && docName) {
    const dst = join(ROOT, 'docs/img', `${docName}.png`);
    copyFileSync(path, dst);
    assert.ok(statSync(dst).size < 300_000, `${dst} is over 300 KB`);
  }
}
async function waitForScreen(key) {
  await tid(`screen-${key}`).waitFor();
  await page.waitForLoadState('networkidle');
}
async function waitJobs(id, n) {
  for (let i = 0; i < 600; i++) {
    const jobs = await api(`/api/jobs?session_id=${id}`);
    if (jobs.length >= n && jobs.every((j) => j.state === 'succeeded' || j.state === 'failed')) return jobs;
    await new Promise((r) => setTimeout(r, 200));
  }
  throw new Error('jobs did not finish');
}

before(async () => {
  bundleDir = join(tempDir('chaincal-e2e-op-'), 'A');
  simulate(bundleDir, { scene: 'A', seed: 1, scale: 0.25, captures: 3, shots: 2, shotImages: true });
  bundle = JSON.parse(readFileSync(join(bundleDir, 'session.json'), 'utf8'));
  truth = JSON.parse(readFileSync(join(bundleDir, 'truth.json'), 'utf8'));
  bundleZip = await zipBundle(bundleDir);
  svc = await startService();
  br = await launchBrowser();
});

after(async () => {
  await br?.close();
  await svc?.stop();
  if (bundleDir) rmSync(bundleDir, { recursive: true, force: true });
});

/** The bundle imported as a new session (with its own calibration object). */
async function importBundle() {
  const form = new FormData();
  form.append('file', new Blob([bundleZip]), 'bundle.zip');
  return (await api('/api/bundles', { method: 'POST', body: form })).session_id;
}

async function newPage(width, height) {
  const ctx = await br.browser.newContext({ viewport: { width, height } });
  page = await ctx.newPage();
  portrait = height > width;
  pageErrors = [];
  page.on('pageerror', (e) => pageErrors.push(e.message));
  page.setDefaultTimeout(Number(process.env.E2E_TIMEOUT_MS ?? 60_000));
  return ctx;
}

/** Every step label is shown whole (no "Evaluati…"), and the stepper's marks. */
async function assertStepperReadable() {
  const cut = await page.evaluate(() => [...document.querySelectorAll('.stepper .label')]
    .filter((e) => getComputedStyle(e).display !== 'none' && e.scrollWidth > e.clientWidth + 1).map((e) => e.textContent));
  assert.deepEqual(cut, [], `truncated step labels: ${cut}`);
}

/** Nests: the unit changed after saving says "not stored", also after a reload; back to mm: stored. */
async function unitChangeIsNotStored(id) {
  await page.goto(`${svc.base}/#/s/${id}/2`);
  await waitForScreen('nests');
  await tid('nests-sync').waitFor();
  assert.equal(await tid('nests-sync').getAttribute('data-state'), 'stored');
  assert.equal(await tid('step-nests').getAttribute('data-done'), 'true');
  await tid('tracker-unit').selectOption('m');
  await tid('nests-not-stored').waitFor();
  assert.equal(await tid('nests-sync').getAttribute('data-state'), 'edited');
  assert.match(await text('nests-not-stored'), /not stored: tracker reading of nest r; tracker reading of nest g; tracker reading of nest b differ/);
  assert.equal(await tid('step-nests').getAttribute('data-done'), 'false');
  await page.reload();
  await waitForScreen('nests');
  await tid('nests-not-stored').waitFor();
  assert.equal(await tid('tracker-unit').inputValue(), 'm');
  assert.match(await text('step-status'), /save the nests and readings \(edited here, not stored\)/);
  await tid('tracker-unit').selectOption('mm');
  await page.waitForFunction(() => document.querySelector('[data-testid=nests-sync]')?.getAttribute('data-state') === 'stored');
  assert.equal(await tid('nests-not-stored').count(), 0);
}

/** The element lies whole inside the viewport and, unless it is a modal dialog (drawn over the
 *  bar), above the sticky bottom bar. */
async function assertOnScreen(id, { width, height }, { overBar = false } = {}) {
  const box = await tid(id).boundingBox();
  const bar = await tid('stepnav').boundingBox();
  const bottom = overBar ? height : bar.y;
  assert.ok(box.y >= 0 && box.y + box.height <= bottom + 0.5 && box.x >= 0 && box.x + box.width <= width + 0.5,
    `${id} ${JSON.stringify(box)}, bar ${JSON.stringify(bar)}, viewport ${width}×${height}`);
}

/** The whole operator scenario at one viewport, on a session of its own. */
async function operatorScenario(t, { width, height }) {
  const ctx = await newPage(width, height);
  const sid = await importBundle();
  const detail = await api(`/api/sessions/${sid}`);
  assert.equal(detail.captures.length, 3);
  let failedJob;

  await t.test('a wrong chain image names its link; the file name is the uploaded one', async () => {
    await page.goto(`${svc.base}/#/s/${sid}/1`);
    await waitForScreen('chain');
    await tid('link-0-remove').waitFor();
    // Link 1 is P0 → P1; upload link 2's image (P1 and P2) there.
    await tid('link-0-file').setInputFiles(join(bundleDir, bundle.chain[1].image));
    await tid('link-0-flag-missing').waitFor();
    const msg = await text('link-0-flag-missing');
    assert.match(msg, /P0 was not found\. P2 was detected instead: this image shows link 2 \(P1 → P2\), not P0 → P1/, msg);
    assert.ok((await tid('link-0').textContent()).includes('02.png'));
    assert.ok(!(await tid('link-0').textContent()).includes('chain/01-02.png'));
    await shot('op-01-wrong-chain-image', { landscape: 'wizard-1-wrong-image' });
  });

  await t.test('the failed run shows the service\'s message above the bottom bar; the image is replaced', async () => {
    await tid('step-capture').click();
    await waitForScreen('capture');
    await tid('run-button').click();
    await tid('run-failed').waitFor({ timeout: 120_000 });
    await page.waitForTimeout(300); // the scroll into view
    await assertOnScreen('run-failed', { width, height });
    failedJob = (await api(`/api/jobs?session_id=${sid}`))[0];
    assert.equal(failedJob.state, 'failed');
    assert.ok((await text('run-failed')).includes(failedJob.error.message), await text('run-failed'));
    assert.ok(!(await text('run-failed')).includes('[object Object]'));
    await shot('op-08-run-failed');
    const failedRow = (await api(`/api/sessions/${sid}/audit`)).find((e) => e.source === 'job');
    assert.equal(failedRow.what, `job ${failedJob.id} failed: ${failedJob.error.message}`);
    // Remove the wrong image: the link is empty, and the service has one chain image left.
    await tid('step-chain').click();
    await waitForScreen('chain');
    await tid('link-0-remove').click();
    await page.waitForFunction(() => !document.querySelector('[data-testid=link-0-preview]'));
    assert.equal((await api(`/api/sessions/${sid}`)).object.chain.length, 1);
    // Upload the right one again.
    await tid('link-0-file').setInputFiles(join(bundleDir, bundle.chain[0].image));
    await page.locator('[data-testid=link-0-ok], [data-testid=link-0-flag-weak]').first().waitFor();
    const chain = (await api(`/api/sessions/${sid}`)).object.chain;
    assert.deepEqual(chain.map((l) => [l.plates, l.filename]).sort(), [[['P0', 'P1'], 'chain/01.png'], [['P1', 'P2'], 'chain/02.png']]);
  });

  await t.test('nests: a unit changed after saving is "not stored"; a value in metres is flagged before saving', async () => {
    await unitChangeIsNotStored(sid);
    await assertStepperReadable();
    const before = await Promise.all(['x', 'y', 'z'].map((a) => tid(`tracker-g-${a}`).inputValue()));
    // Tracker readings are wide enough for a full reading.
    await tid('tracker-g-x').fill('-12345.6789');
    const w = await tid('tracker-g-x').evaluate((e) => ({ w: e.getBoundingClientRect().width, fits: e.scrollWidth <= e.clientWidth }));
    assert.ok(w.w >= 110 && w.fits, JSON.stringify(w));
    // Metres typed while the unit says mm: named before saving, Save needs an explicit tick.
    for (const [i, a] of ['x', 'y', 'z'].entries()) await tid(`tracker-g-${a}`).fill(String(Number(before[i]) / 1000));
    await tid('distance-warning').waitFor();
    assert.match(await text('distance-warning'), /the units of the readings may be wrong/);
    assert.ok(await tid('save-nests').isDisabled());
    await tid('nests-save-anyway').waitFor();
    await tid('distance-warning').scrollIntoViewIfNeeded();
    await shot('op-02-nests-not-stored', { landscape: 'wizard-2-not-stored' });
    await tid('nests-save-anyway').check();
    assert.ok(await tid('save-nests').isEnabled());
    for (const [i, a] of ['x', 'y', 'z'].entries()) await tid(`tracker-g-${a}`).fill(before[i]);
    await page.waitForFunction(() => document.querySelector('[data-testid=nests-sync]')?.getAttribute('data-state') === 'stored');
    // Remove the stored reading of nest g: the service has r and b left, the page says "not
    // stored"; Save stores the typed one again.
    await tid('tracker-g-remove').click();
    await tid('nests-not-stored').waitFor();
    const left = (await api(`/api/sessions/${sid}`)).object.tracker_nests.map((r) => r.point_name);
    assert.deepEqual([...new Set(left)].sort(), ['b', 'r']);
    await tid('save-nests').click();
    await page.waitForFunction(() => document.querySelector('[data-testid=nests-sync]')?.getAttribute('data-state') === 'stored');
    const g = (await api(`/api/sessions/${sid}`)).object.tracker_nests.filter((r) => r.point_name === 'g').pop();
    assert.deepEqual(g.value_mm.map((v) => v.toFixed(6)), before.map((v) => Number(v).toFixed(6)));
  });

  await t.test('each step is a URL: Back, Forward and reload land where the operator was', async () => {
    await tid('step-capture').click();
    await waitForScreen('capture');
    await tid('step-evaluation').click();
    await waitForScreen('evaluation');
    await page.goBack();
    await waitForScreen('capture');
    assert.match(page.url(), new RegExp(`#/s/${sid}/3$`));
    await page.goBack();
    await waitForScreen('nests');
    await page.goForward();
    await waitForScreen('capture');
    await page.reload();
    await waitForScreen('capture');
    assert.match(page.url(), new RegExp(`#/s/${sid}/3$`));
  });

  await t.test('a stored capture removed and one pose edited; a double tap runs one job on the remaining two', async () => {
    await tid('capture-2-remove').click();
    await page.waitForFunction(() => !document.querySelector('[data-testid=capture-2]'));
    assert.equal((await api(`/api/sessions/${sid}`)).captures.length, 2);
    // Edit capture 1's heading (same angle, typed in radians).
    const yaw = bundle.captures[0].robot_pose.yaw_deg;
    await tid('capture-0-edit').click();
    await tid('capture-0-edited').waitFor();
    await tid('capture-0-pose-angle-unit').selectOption('rad');
    await tid('capture-0-pose-yaw').fill(String((yaw * Math.PI) / 180));
    await tid('capture-0-save-pose').click();
    await tid('capture-0-stored').waitFor();
    const stored = (await api(`/api/sessions/${sid}`)).captures[0].robot_pose;
    assert.ok(Math.abs(stored.yaw_deg - yaw) < 1e-9, `${stored.yaw_deg} vs ${yaw}`);
    // Double tap on Run: one job, one result (the failed run above stored none).
    const jobsBefore = (await api(`/api/jobs?session_id=${sid}`)).length;
    await tid('run-button').dblclick();
    const jobs = await waitJobs(sid, jobsBefore + 1);
    assert.equal(jobs.length, jobsBefore + 1, JSON.stringify(jobs));
    assert.equal(jobs[0].state, 'succeeded', JSON.stringify(jobs[0].error));
    await page.waitForFunction((s) => document.querySelector('[data-testid=run-job-state]')?.textContent === s, `job ${jobs[0].id}: succeeded`, { timeout: 120_000 });
    assert.equal(await tid('run-failed').count(), 0);
    assert.equal((await api(`/api/sessions/${sid}/results`)).length, 1);
    const res = await api(`/api/sessions/${sid}/result`);
    assert.equal(res.captures.length, 2);
    await tid('capture-result').waitFor();
    await page.waitForLoadState('networkidle');
    assert.ok(!(await text('step-status')).includes('run the calibration'));
  });

  await t.test('evaluation: the predicted pixel is marked; pixels typed and imported from CSV', async () => {
    await tid('step-evaluation').click();
    await waitForScreen('evaluation');
    const note = await text('shot-0-picker-predicted-note');
    const [u, v] = note.match(/x = (-?[\d.]+), y = (-?[\d.]+)/).slice(1).map(Number);
    const [tu, tv] = truth.evaluation.shots[0].point_px;
    assert.ok(Math.hypot(u - tu, v - tv) < 15, `predicted (${u}, ${v}), true (${tu}, ${tv})`);
    await tid('shot-0-picker-predicted').waitFor({ state: 'attached' });
    await tid('shot-0-picker').scrollIntoViewIfNeeded();
    await shot('op-03-predicted', { landscape: 'wizard-4-predicted' });
    // Type the true pixel of shot 1.
    await tid('shot-0-edit').click();
    await tid('shot-0-u').fill(String(tu));
    await tid('shot-0-v').fill(String(tv));
    await tid('shot-0-save').click();
    await tid('shot-0-stored').waitFor();
    let shots = (await api(`/api/sessions/${sid}`)).evaluation.shots;
    assert.deepEqual(shots[0].point_px, [tu, tv]);
    // Import shot 2's pixel from CSV.
    const [su, sv] = truth.evaluation.shots[1].point_px;
    await tid('pixel-import').locator('summary').click();
    await tid('pixel-paste').fill(`shot,x,y\n2,${su},${sv}\n`);
    await tid('pixel-apply').click();
    await tid('pixel-import-note').waitFor();
    assert.equal(await text('pixel-import-note'), '1 pixel position applied.');
    shots = (await api(`/api/sessions/${sid}`)).evaluation.shots;
    assert.deepEqual(shots[1].point_px, [su, sv]);
    // The reference point in the wrong unit is flagged before any run: no shot would see it.
    assert.equal(await tid('reference-predicted-warning').count(), 0);
    await tid('reference-unit').selectOption('m');
    await tid('reference-predicted-warning').waitFor();
    assert.match(await text('reference-predicted-warning'), /falls outside every shot's image/);
    await tid('reference-unit').selectOption('mm');
    await tid('reference-predicted-warning').waitFor({ state: 'detached' });
  });

  await t.test('finalise asks for a confirmation; the audit trail in words', async () => {
    await tid('step-result').click();
    await waitForScreen('result');
    // The shots' pixels were typed after the run: the result is out of date, Finalise is off
    // until it runs again.
    await tid('result-stale').waitFor();
    assert.match(await text('result-stale'), /evaluation shots 1 \(.*\): point_px changed/);
    assert.ok(await tid('finalise').isDisabled());
    const jobsNow = (await api(`/api/jobs?session_id=${sid}`)).length;
    await tid('stale-run-button').click();
    await waitJobs(sid, jobsNow + 1);
    await page.waitForFunction(() => !document.querySelector('[data-testid=result-stale]'), null, { timeout: 120_000 });
    const res = await api(`/api/sessions/${sid}/result`);
    assert.deepEqual((res.checks ?? []).filter((c) => c.status === 'fail'), []); // a clean Scene A
    await tid('finalise').click();
    await tid('finalise-dialog').waitFor();
    await assertOnScreen('finalise-dialog', { width, height }, { overBar: true });
    assert.equal(await tid('finalise-failing').count(), 0);
    await shot('op-04-finalise', { landscape: 'wizard-5-finalise' });
    await tid('finalise-dialog-cancel').click();
    assert.equal((await api(`/api/sessions/${sid}`)).finalised, null); // a tap alone finalises nothing
    await tid('finalise').click();
    await tid('finalise-dialog-confirm').click();
    await tid('finalised-badge').waitFor();
    assert.ok((await api(`/api/sessions/${sid}`)).finalised);
    await tid('audit').scrollIntoViewIfNeeded();
    const what = await page.locator('[data-testid^="audit-what-"]').allTextContents();
    for (const w of ['chain image 1 removed', 'capture 3 removed', 'robot pose of capture 1 changed', 'evaluation shot 1 changed',
      'evaluation shot 2 changed', `job ${failedJob.id} failed: ${failedJob.error.message}`]) {
      assert.ok(what.includes(w), `${w} not in ${what.join(' | ')}`);
    }
    assert.ok(what.some((w) => /^run requested \(job \d+\)$/.test(w)), what.join(' | '));
    assert.ok(what.some((w) => /^job \d+ succeeded: result \d+$/.test(w)), what.join(' | '));
    assert.ok(what.every((w) => !w.includes('{session_id}') && !/^(POST|PUT|PATCH|DELETE) /.test(w)), what.join(' | '));
    const who = await page.locator('[data-testid^="audit-who-"]').allTextContents();
    assert.ok(who.every((w) => !/:\d+:/.test(w)), who.join(' | '));
    await page.evaluate(() => document.querySelector('[data-testid=result-audit]').scrollIntoView({ block: 'start' }));
    await shot('op-05-audit', { landscape: 'wizard-5-audit' });
  });

  await t.test('the sessions list shows the result figures', async () => {
    await page.goto(`${svc.base}/#/`);
    await tid(`figures-${sid}`).waitFor();
    const res = await api(`/api/sessions/${sid}/result`);
    const f = (await api('/api/sessions')).find((r) => r.id === sid).figures;
    const shown = await text(`figures-${sid}`);
    const t1 = (x) => x.toFixed(1).replace('-', '\u2212');
    assert.ok(shown.includes(`(${res.H_ccs_rcs.slice(0, 3).map((r) => t1(r[3])).join(', ')}) mm`), shown);
    assert.ok(shown.includes(`${f.rotation_angle_deg.toFixed(2)}°`), shown);
    assert.match(await text(`eperp-${sid}`), /^\d+\.\d\d mm$/);
    assert.ok((await text(`worst-${sid}`)).length > 0);
    await tid(`figures-${sid}`).scrollIntoViewIfNeeded();
    await shot('op-06-sessions', { landscape: 'wizard-sessions' });
  });

  await t.test('a session whose calibration object is frozen offers a new revision', async () => {
    const d = await api(`/api/sessions/${sid}`);
    const b = await api('/api/sessions', {
      method: 'POST', headers: { 'Content-Type': 'application/json' },
      body: JSON.stringify({ name: 'shares the object', robot_id: d.robot.id, object_id: d.object_id, cameras: { robot: bundle.cameras.robot } }),
    });
    await page.goto(`${svc.base}/#/s/${b.id}/2`);
    await waitForScreen('nests');
    await tid('save-nests').click();
    await tid('new-revision').waitFor();
    assert.match(await text('nests-error'), /revision/);
    assert.match(await text('new-revision'), /new revision/);
    await tid('new-revision').scrollIntoViewIfNeeded();
    await shot('op-07-revision', { landscape: 'wizard-2-revision' });
    await tid('new-revision-button').click();
    await page.waitForURL((u) => !u.hash.startsWith(`#/s/${b.id}/`));
    await waitForScreen('nests');
    const rev = await api(`/api/sessions/${Number(page.url().match(/#\/s\/(\d+)\//)[1])}`);
    assert.equal(rev.parent_id, b.id);
    assert.notEqual(rev.object_id, d.object_id);
  });

  await t.test('a revision with a capture 5° off: its failing check on its card, not ✓; finalising needs a reason', async () => {
    // A revision of the finalised session: its inputs (shown as stored), an editable copy of its object.
    const revA = (await api(`/api/sessions/${sid}/revisions`, { method: 'POST' })).id;
    await page.goto(`${svc.base}/#/s/${revA}/2`);
    await waitForScreen('nests');
    // (A hash change from the previous session's page: wait for this session's state.)
    await page.waitForFunction(() => document.querySelector('[data-testid=nests-sync]')?.getAttribute('data-state') === 'stored');
    // Capture 2's heading 5° off (an operator slip the heading check names), then a double tap on Run: one job.
    const cap = (await api(`/api/sessions/${revA}`)).captures[1].robot_pose;
    await api(`/api/sessions/${revA}/captures/1`, {
      method: 'PATCH', headers: { 'Content-Type': 'application/json' },
      body: JSON.stringify({ robot_pose: { reflector_tcs: cap.reflector_tcs, yaw_deg: cap.yaw_deg + 5, units: 'mm' } }),
    });
    await tid('step-capture').click();
    await waitForScreen('capture');
    await tid('run-button').dblclick();
    const jobs = await waitJobs(revA, 1);
    assert.equal(jobs.length, 1, JSON.stringify(jobs));
    await page.waitForFunction((s) => document.querySelector('[data-testid=run-job-state]')?.textContent === s, `job ${jobs[0].id}: succeeded`, { timeout: 120_000 });
    const res = await api(`/api/sessions/${revA}/result`);
    const failing = (res.checks ?? []).filter((c) => c.status === 'fail');
    // The checks are shown beside the inputs they name, and a failing check is not a ✓.
    const onCapture = failing.find((c) => (c.field ?? '').startsWith('captures[1]'));
    assert.ok(onCapture, JSON.stringify(failing));
    const box = tid(`capture-1-checks-${onCapture.id}`);
    await box.waitFor();
    assert.ok((await box.textContent()).includes(onCapture.message));
    assert.equal(await tid('step-capture').getAttribute('data-failing'), 'true');
    assert.equal(await tid('step-capture').getAttribute('data-done'), 'false');
    await box.scrollIntoViewIfNeeded();
    await shot('op-09-capture-check', { portrait: 'wizard-3-check' });
    // Finalise: the dialog lists the failing check and needs a reason, sent as override_reason.
    await tid('step-result').click();
    await waitForScreen('result');
    await tid('finalise').click();
    await tid('finalise-dialog').waitFor();
    await assertOnScreen('finalise-dialog', { width, height }, { overBar: true });
    await tid('finalise-failing').waitFor();
    assert.ok(await tid('finalise-dialog-confirm').isDisabled());
    await tid('override-reason').fill('heading checked on the robot: the IMU was re-zeroed');
    await shot('op-10-override', { portrait: 'wizard-5-override' });
    await tid('finalise-dialog-confirm').click();
    await tid('finalised-badge').waitFor();
    const fin = (await api(`/api/sessions/${revA}`)).finalised;
    assert.equal(fin.override_reason, 'heading checked on the robot: the IMU was re-zeroed');
    const trail = await api(`/api/sessions/${revA}/audit`);
    assert.ok(trail.some((e) => e.what.includes('heading checked on the robot')), trail.map((e) => e.what).join(' | '));
    await assertStepperReadable();
  });

  await t.test('set-up: the dictionary is named whole; messages name the camera', async () => {
    await page.goto(`${svc.base}/#/new`);
    await waitForScreen('setup');
    const label = await tid('plate-P0-dict').evaluate((s) => s.options[s.selectedIndex].textContent);
    assert.equal(label, '5×5, 1000 markers');
    const missing = await text('setup-missing');
    assert.ok(missing.includes('camera aux: width must be a number') && missing.includes('camera robot: width must be a number'), missing);
    await assertStepperReadable();
  });
  assert.deepEqual(pageErrors, []);
  await ctx.close();
}

for (const viewport of [{ width: 1024, height: 768 }, { width: 768, height: 1024 }]) {
  test(`${viewport.width}×${viewport.height}: an operator corrects, navigates, runs once and finalises`, { timeout: 420_000 },
    (t) => operatorScenario(t, viewport));
}

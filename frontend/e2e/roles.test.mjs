// End-to-end: roles in the page, at 1024×768 and 768×1024, against a real `chaincal serve` with
// accounts, in Debian's Chromium. Two tablets (two browser contexts): an operator and a reviewer
// log in. The reviewer sees no Import, New calibration, Continue, Add capture or Remove, Run off,
// and the reason ("reviewers sign off; operators edit"); the operator sees Finalise off with the
// reason; the reviewer finalises, and the operator's tablet then shows the finalised session.
import assert from 'node:assert/strict';
import { after, before, test } from 'node:test';
import { VIEWPORTS, startCell, stopCell, waitJobs } from './harness.mjs';

const REASON = 'reviewers sign off; operators edit';
const PASSWORD = 'correct horse battery staple';
let cell;
let admin; // api of the logged-in admin

/** Log in over the API: an `api(path, init)` that sends the session cookie and the CSRF token. */
async function loginApi(base, name) {
  const r = await fetch(`${base}/api/auth/login`, { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify({ name, password: PASSWORD }) });
  assert.equal(r.status, 200, await r.clone().text());
  const me = await r.json();
  const cookie = r.headers.getSetCookie().map((c) => c.split(';')[0]).join('; ');
  return async (path, init = {}) => {
    const res = await fetch(`${base}${path}`, { ...init, headers: { ...(init.headers ?? {}), Cookie: cookie, 'X-CSRF-Token': me.csrf_token } });
    if (!res.ok) throw new Error(`${path}: HTTP ${res.status} ${await res.clone().text()}`);
    return res.status === 204 ? null : res.json();
  };
}

const json = (method, body) => ({ method, headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });

before(async () => {
  cell = await startCell('chaincal-e2e-roles-', { scene: 'A', seed: 1, scale: 0.25, captures: 3 });
  // Open single-user mode until the first account: the local admin adds it.
  await cell.api('/api/users', json('POST', { name: 'ada', role: 'admin', password: PASSWORD }));
  admin = await loginApi(cell.svc.base, 'ada');
  await admin('/api/users', json('POST', { name: 'olga', role: 'operator', password: PASSWORD }));
  await admin('/api/users', json('POST', { name: 'rita', role: 'reviewer', password: PASSWORD }));
});
after(() => stopCell(cell));

async function tablet(vp, name) {
  const ctx = await cell.br.browser.newContext({ viewport: vp, hasTouch: true });
  const page = await ctx.newPage();
  page.setDefaultTimeout(Number(process.env.E2E_TIMEOUT_MS ?? 60_000));
  const tid = (id) => page.getByTestId(id);
  await page.goto(`${cell.svc.base}/#/`);
  await tid('login-name').fill(name);
  await tid('login-password').fill(PASSWORD);
  await tid('login-submit').click();
  await tid('user-name').waitFor();
  // Logged in, the top bar is one row, also on a portrait tablet.
  const bar = await page.locator('header.topbar').evaluate((e) => e.getBoundingClientRect().height);
  assert.ok(bar < 70, `the top bar is ${bar} px high (two rows)`);
  return { ctx, page, tid };
}

for (const vp of VIEWPORTS) {
  const label = `${vp.width}x${vp.height}`;

  test(`roles in the page: a reviewer sees no edit control, an operator no Finalise, each with the reason (${label})`, { timeout: 400_000 }, async () => {
    const form = new FormData();
    form.append('file', new Blob([cell.zip]), 'bundle.zip');
    const sid = (await admin('/api/bundles', { method: 'POST', body: form })).session_id;
    await admin(`/api/sessions/${sid}/run`, { method: 'POST' });
    assert.equal((await waitJobs(admin, sid, 1))[0].state, 'succeeded');
    const rv = await tablet(vp, 'rita');
    const op = await tablet(vp, 'olga');

    // The reviewer's sessions list: no Import, New calibration or Continue; the reason instead.
    await rv.tid(`session-row-${sid}`).waitFor();
    assert.match(await rv.tid('sessions-role').textContent(), new RegExp(`signed in as reviewer: ${REASON}`));
    for (const id of ['import-bundle', 'start-new', 'nav-new', `continue-${sid}`]) assert.equal(await rv.tid(id).count(), 0, `${id} is shown to a reviewer`);
    // The operator's list has them.
    await op.tid(`continue-${sid}`).waitFor();
    assert.equal(await op.tid('sessions-role').count(), 0);
    assert.equal(await op.tid('import-bundle').count(), 1);

    // Captures: the reviewer (even on the editing URL) sees them read-only, with the reason.
    await rv.page.goto(`${cell.svc.base}/#/s/${sid}/3`);
    await rv.tid('capture-2-stored').waitFor();
    assert.match(await rv.tid('role-banner').textContent(), new RegExp(REASON));
    for (const id of ['add-capture', 'capture-0-remove', 'capture-0-edit']) assert.equal(await rv.tid(id).count(), 0, `${id} is shown to a reviewer`);
    assert.ok(await rv.tid('run-button').isDisabled());
    await op.page.goto(`${cell.svc.base}/#/s/${sid}/3`);
    await op.tid('capture-2-stored').waitFor();
    assert.equal(await op.tid('role-banner').count(), 0);
    assert.equal(await op.tid('add-capture').count(), 1);
    assert.ok(await op.tid('capture-0-remove').isEnabled());

    // Result: the operator sees Finalise off, with why; the reviewer finalises.
    await op.page.goto(`${cell.svc.base}/#/s/${sid}/5`);
    await op.tid('finalise').waitFor();
    assert.ok(await op.tid('finalise').isDisabled());
    assert.match(await op.tid('finalise-role').textContent(), new RegExp(`Finalise is off: you are signed in as operator: ${REASON}`));
    await rv.page.goto(`${cell.svc.base}/#/s/${sid}/5`);
    await rv.tid('finalise').waitFor();
    assert.equal(await rv.tid('finalise-role').count(), 0);
    await rv.tid('finalise').click();
    await rv.tid('finalise-dialog').waitFor();
    if (await rv.tid('override-reason').count()) await rv.tid('override-reason').fill('simulated cell, checks reviewed');
    await rv.tid('finalise-dialog-confirm').click();
    await rv.tid('finalised-badge').waitFor();
    // New revision is an edit: off for the reviewer with the reason, on for the operator.
    assert.ok(await rv.tid('result-new-revision-button').isDisabled());
    assert.match(await rv.tid('result-new-revision-button').getAttribute('title'), new RegExp(REASON));
    await op.page.reload();
    await op.tid('finalised-badge').waitFor();
    assert.ok(await op.tid('result-new-revision-button').isEnabled());
    assert.ok((await admin(`/api/sessions/${sid}`)).finalised, 'the service holds the sign-off');
    await rv.ctx.close();
    await op.ctx.close();
  });
}

// End-to-end: the next-best-view guidance in the wizard's chain and capture steps, in Debian's
// Chromium at 1024×768 and 768×1024. A rendered Scene A session (1 image per link, 1 capture,
// scale 0.4) is imported and computed; the capture step shows the API's top suggestion with its
// predicted gain and the top view with the suggested position, the chain step also the best
// chain image. Then the operator follows it: the simulator renders the suggested capture
// (`chaincal simulate --into --add`), it is uploaded with its pose in the wizard (the card says
// the last run does not include it), and a Run brings "Target reached: you can stop" without a
// page reload.
// Screenshots into test-output/screenshots/ (20-* onwards).
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { after, before, test } from 'node:test';
import { PYTHON, ROOT, SCREENSHOTS, ensureDir, launchBrowser, simulate, startService, tempDir, zipBundle } from './harness.mjs';

let svc;
let browser;
let sid;
let dir;

const api = async (path, init) => {
  const r = await fetch(`${svc.base}${path}`, init);
  assert.ok(r.ok, `${path}: HTTP ${r.status} ${await r.clone().text()}`);
  return r.json();
};

async function waitJob(id) {
  for (let k = 0; k < 600; k++) {
    const j = await api(`/api/jobs/${id}`);
    if (j.state === 'succeeded' || j.state === 'failed') return j;
    await new Promise((r) => setTimeout(r, 250));
  }
  throw new Error(`job ${id} did not finish`);
}

before(async () => {
  dir = join(tempDir(), 'bundle');
  simulate(dir, { scene: 'A', seed: 1, scale: 0.4, captures: 1, shots: 0 });
  svc = await startService();
  const form = new FormData();
  form.append('file', new Blob([await zipBundle(dir)]), 'bundle.zip');
  sid = (await api('/api/bundles', { method: 'POST', body: form })).session_id;
  const job = await api(`/api/sessions/${sid}/run`, { method: 'POST' });
  assert.equal((await waitJob(job.job_id)).state, 'succeeded');
  ({ browser } = await launchBrowser());
});

after(async () => {
  await browser?.close();
  await svc?.stop();
});

async function open(width, height) {
  const ctx = await browser.newContext({ viewport: { width, height } });
  const page = await ctx.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  return { ctx, page, errors };
}

async function fitsWidth(page, testid, width) {
  const box = await page.getByTestId(testid).boundingBox();
  assert.ok(box && box.x >= 0 && box.x + box.width <= width + 1, `${testid} inside the ${width} px screen`);
  const over = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
  assert.ok(over <= 1, `no horizontal scrolling (${over} px)`);
}

for (const [width, height, tag] of [[1024, 768, ''], [768, 1024, '-portrait']]) {
  test(`capture and chain steps show the top suggestion at ${width}×${height}`, { timeout: 180_000 }, async () => {
    const nb = await api(`/api/sessions/${sid}/next-best`);
    const top = nb.candidates[0];
    const { ctx, page, errors } = await open(width, height);
    try {
      await page.goto(`${svc.base}/#/s/${sid}/3`);
      const card = page.getByTestId('next-best');
      await card.getByTestId('next-best-top').waitFor({ timeout: 60_000 });
      assert.match(await page.getByTestId('next-best-top').textContent(), new RegExp(top.instruction.slice(0, 40).replace(/[.*+?^${}()|[\]\\]/g, '\\$&')));
      const gain = (await page.getByTestId('next-best-top-gain').textContent()).trim();
      assert.equal(gain, `σ_t ${nb.current.translation_mm.toFixed(2)} → ${top.predicted_sigma.translation_mm.toFixed(2)} mm, ` +
        `σ_r ${nb.current.rotation_deg.toFixed(3)} → ${top.predicted_sigma.rotation_deg.toFixed(3)}°`);
      assert.ok(top.predicted_sigma.translation_mm < nb.current.translation_mm);
      await page.getByTestId('next-best-top-topview-pick').waitFor();
      assert.equal(await page.getByTestId('next-best-reached').count(), 0, 'the default target is not reached yet');
      await fitsWidth(page, 'next-best', width);
      ensureDir(SCREENSHOTS);
      await card.scrollIntoViewIfNeeded();
      await page.screenshot({ path: join(SCREENSHOTS, `20-next-best-capture${tag}.png`) });

      await page.goto(`${svc.base}/#/s/${sid}/1`);
      await page.getByTestId('next-best-top').waitFor({ timeout: 60_000 });
      const chain = nb.candidates.find((c) => c.kind === 'chain_image');
      if (top.kind !== 'chain_image') {
        await page.getByTestId('next-best-step').waitFor();
        assert.match(await page.getByTestId('next-best-step').textContent(), new RegExp(`${chain.link.replace('-', '–')}`));
      }
      await fitsWidth(page, 'next-best', width);
      await page.getByTestId('next-best').scrollIntoViewIfNeeded();
      await page.screenshot({ path: join(SCREENSHOTS, `21-next-best-chain${tag}.png`) });
      assert.deepEqual(errors, []);
    } finally {
      await ctx.close();
    }
  });
}

test('following the suggestion: upload the suggested capture, run, "Target reached: you can stop", without a reload', { timeout: 300_000 }, async () => {
  // the operator takes the top suggestion: the simulator renders it into the bundle folder
  const nb = await api(`/api/sessions/${sid}/next-best`);
  const top = nb.candidates[0];
  assert.equal(top.kind, 'capture', 'from one capture, a second capture is the best next image');
  // A target the top suggestion reaches: translation halfway between the sigma now and the one
  // predicted with the image, rotation above both. (The default, 1.0 mm / 0.05 deg, takes more
  // than one image here since the sigma carries the systematic terms.)
  const target = {
    translation_mm: (nb.current.translation_mm + top.predicted_sigma.translation_mm) / 2,
    rotation_deg: 1.05 * Math.max(nb.current.rotation_deg, top.predicted_sigma.rotation_deg),
  };
  assert.ok(top.predicted_sigma.translation_mm < 0.95 * nb.current.translation_mm, JSON.stringify({ now: nb.current, top: top.predicted_sigma }));
  await api(`/api/sessions/${sid}/target`, { method: 'PUT', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(target) });
  const view = join(tempDir(), 'view.json');
  writeFileSync(view, JSON.stringify(top));
  execFileSync(PYTHON, ['-m', 'chaincal.cli', 'simulate', '--into', dir, '--add', view, '--seed', '3'], { cwd: ROOT, stdio: 'inherit' });
  const cap = JSON.parse(readFileSync(join(dir, 'session.json'), 'utf8')).captures.at(-1);
  const { ctx, page, errors } = await open(1024, 768);
  const tid = (id) => page.getByTestId(id);
  try {
    await page.goto(`${svc.base}/#/s/${sid}/3`);
    await tid('next-best-top').waitFor({ timeout: 60_000 });
    await page.evaluate(() => { window.__marker = 'same page'; });
    await tid('add-capture').click();
    await tid('capture-1-file').setInputFiles(join(dir, cap.image));
    await tid('capture-1-preview').waitFor();
    for (const [k, a] of ['x', 'y', 'z'].entries()) await tid(`capture-1-pose-reflector-${a}`).fill(String(cap.robot_pose.reflector_tcs[k]));
    await tid('capture-1-pose-yaw').fill(String(cap.robot_pose.yaw_deg));
    await tid('capture-1-add').click();
    await tid('capture-1-stored').waitFor();
    await tid('next-best-pending').waitFor({ timeout: 60_000 });
    assert.match(await tid('next-best-pending').textContent(), /1 new image since the last run/);
    await tid('run-button').click();
    await tid('next-best-reached').waitFor({ timeout: 240_000 });
    assert.equal((await tid('next-best-reached').textContent()).trim(), 'Target reached: you can stop.');
    assert.equal(await page.evaluate(() => window.__marker), 'same page', 'no page reload');
    assert.equal(await tid('next-best-top').count(), 0);
    assert.equal(await tid('next-best-pending').count(), 0);
    const now = await api(`/api/sessions/${sid}/next-best`);
    assert.equal(now.current.reached, true);
    // the re-run's sigma is the predicted one within 25 %
    assert.ok(Math.abs(now.current.translation_mm / top.predicted_sigma.translation_mm - 1) < 0.25);
    assert.match(await tid('next-best-current').textContent(), new RegExp(`σ_t ${now.current.translation_mm.toFixed(2)} mm`));
    await page.evaluate(() => document.querySelector('[data-testid=next-best]').scrollIntoView({ block: 'start' }));
    await page.screenshot({ path: join(SCREENSHOTS, '22-next-best-reached.png') });
    assert.deepEqual(errors, []);
  } finally {
    await ctx.close();
  }
});

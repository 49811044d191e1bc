// End-to-end: the result views against `chaincal serve --demo` in Debian's Chromium. A computed
// session's result step shows the joint adjustment (σ as in the API's result), the embedded 3D
// view draws its scene (viser "Connected", a canvas, a screenshot that is not blank) and the audit
// trail; the study page shows the API's tables and names the calibration and shot of a tapped
// point; a study is created in the browser; the planner predicts Scene B worse than Scene A; a
// bundle rendered with print errors and settings.plate_scale = "estimate" shows each plate's print
// scale within 3 shown σ of the truth, at 768 px wide.
// Screenshots at 1024×768 into test-output/screenshots/ (10-* onwards); CHAINCAL_DOCS_IMG=1 also
// refreshes docs/img/.
import assert from 'node:assert/strict';
import { execFile } from 'node:child_process';
import { copyFileSync, readFileSync, rmSync, statSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { promisify } from 'node:util';
import { after, before, test } from 'node:test';
import { chromium } from 'playwright-core';
import { CHROMIUM, PYTHON, ROOT, ensureDir, SCREENSHOTS, startService, tempDir, zipBundle } from './harness.mjs';

const W = 1024;
const H = 768;
let svc;
let browser;
let ctx;
let page;
const pageErrors = [];
const DOCS = process.env.CHAINCAL_DOCS_IMG === '1';

const tid = (id) => page.getByTestId(id);
/** The wizard's number format (fmt in lib/units.ts): fixed decimals, a true minus sign. */
const fmt = (v, d) => {
  if (v === null || v === undefined || !Number.isFinite(v)) return '—';
  const s = v.toFixed(d);
  return s.startsWith('-') && Number(s) !== 0 ? '\u2212' + s.slice(1) : s.replace(/^-/, '');
};
const text = async (id) => (await tid(id).textContent()).trim();
const api = async (path, init) => {
  const r = await fetch(`${svc.base}${path}`, init);
  assert.ok(r.ok, `${path}: HTTP ${r.status}`);
  return r.json();
};

async function shot(name, docName, locator) {
  ensureDir(SCREENSHOTS);
  const path = join(SCREENSHOTS, `${name}.png`);
  if (locator) await locator.screenshot({ path });
  else await page.screenshot({ path });
  if (DOCS && docName) {
    const dst = join(ROOT, 'docs/img', `${docName}.png`);
    copyFileSync(path, dst);
    assert.ok(statSync(dst).size < 300_000, `${dst} is over 300 KB`);
  }
  return path;
}

/** Pixel variance of a PNG (grey levels 0..255), decoded by the browser itself. */
async function pngVariance(buf) {
  return page.evaluate(async (b64) => {
    const img = new Image();
    img.src = `data:image/png;base64,${b64}`;
    await img.decode();
    const c = document.createElement('canvas');
    c.width = img.width;
    c.height = img.height;
    const g = c.getContext('2d');
    g.drawImage(img, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let s = 0;
    let s2 = 0;
    const n = d.length / 4;
    for (let i = 0; i < d.length; i += 4) {
      const y = 0.299 * d[i] + 0.587 * d[i + 1] + 0.114 * d[i + 2];
      s += y;
      s2 += y * y;
    }
    return s2 / n - (s / n) ** 2;
  }, buf.toString('base64'));
}

/** Tap a scatter point at a spot where no other point covers it. */
async function tapFreePoint(prefix) {
  const hit = await page.evaluate((pre) => {
    // a point on top at its centre, with no other point's centre within 8 px (a tap picks the
    // nearest point, so a near-twin could take it)
    const els = [...document.querySelectorAll(`[data-testid^="${pre}"]`)];
    const centres = els.map((el) => { const r = el.getBoundingClientRect(); return [r.left + r.width / 2, r.top + r.height / 2]; });
    for (const [k, el] of els.entries()) {
      const [x, y] = centres[k];
      if (centres.some(([u, v], j) => j !== k && Math.hypot(u - x, v - y) < 8)) continue;
      const top = document.elementFromPoint(x, y)?.closest('[data-pt]');
      if (top === el) return { id: el.getAttribute('data-testid'), pt: el.getAttribute('data-pt'), x, y };
    }
    return null;
  }, prefix);
  assert.ok(hit, `a free point ${prefix}*`);
  await page.touchscreen.tap(hit.x, hit.y);
  const [gi, i] = hit.pt.split(':').map(Number);
  return { gi, i };
}

before(async () => {
  svc = await startService({ demo: true });
  // Software WebGL (SwiftShader) for viser's canvas in a headless browser without a GPU.
  browser = await chromium.launch({
    executablePath: CHROMIUM,
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--use-gl=angle', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
      '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  });
  ctx = await browser.newContext({ viewport: { width: W, height: H }, hasTouch: true });
  page = await ctx.newPage();
  page.on('pageerror', (e) => pageErrors.push(e.message));
  // the demo computes its sessions in the background
  const deadline = Date.now() + 180_000;
  for (;;) {
    const rows = await api('/api/sessions');
    if (rows.length >= 4 && rows.every((r) => r.latest_result_id !== null)) break;
    assert.ok(Date.now() < deadline, 'the demo sessions were not computed within 180 s');
    await new Promise((r) => setTimeout(r, 1000));
  }
});

after(async () => {
  await browser?.close();
  await svc?.stop();
});

test('result step: joint adjustment as in the API, the 3D view drawn, the audit trail', { timeout: 240_000 }, async () => {
  const rows = await api('/api/sessions');
  const sid = rows.filter((r) => r.n_shots > 0).map((r) => r.id).sort((a, b) => a - b)[0];
  const result = await api(`/api/sessions/${sid}/result`);
  const adj = result.adjusted;
  assert.ok(adj && !adj.error, 'the demo result has an adjusted block');
  await page.goto(`${svc.base}/#/s/${sid}/5?view=1`);
  await tid('adjusted').waitFor();
  const sg = adj.sigmas.H_ccs_rcs;
  for (const [i, a] of ['x', 'y', 'z'].entries()) {
    assert.equal(await text(`adjusted-sigma-t${a}`), fmt(sg.translation_mm[i], 3), `σ t${a}`);
    assert.equal(await text(`adjusted-sigma-r${a}`), fmt(sg.rotation_deg[i], 4), `σ r${a}`);
  }
  assert.equal(await text('adjusted-diff-t'), fmt(adj.sequential.difference_translation_mm, 3));
  assert.equal(await text('adjusted-diff-r'), fmt(adj.sequential.difference_rotation_deg, 4));
  // the budget: one row per group, one bar per axis whose segments add up to 100 %
  const groups = adj.budget.groups;
  assert.equal(await page.locator('[data-testid^="adjusted-budget-row-"]').count(), groups.length);
  for (const ax of ['rx', 'ry', 'rz', 'tx', 'ty', 'tz']) {
    const fr = await page.locator(`[data-testid^="adjusted-budget-chart-seg-${ax}-"]`).evaluateAll((els) => els.map((e) => Number(e.getAttribute('data-fraction'))));
    assert.equal(fr.length, groups.length);
    assert.ok(Math.abs(fr.reduce((a, b) => a + b, 0) - 1) < 1e-3, `${ax} shares add up to 1`);
  }
  const k = ['rx', 'ry', 'rz', 'tx', 'ty', 'tz'].indexOf('tx');
  const f0 = Number(await tid('adjusted-budget-chart-seg-tx-0').getAttribute('data-fraction'));
  const want0 = groups[0].H_ccs_rcs.variance_fraction[k] / groups.reduce((s, g) => s + g.H_ccs_rcs.variance_fraction[k], 0);
  assert.ok(Math.abs(f0 - want0) < 1e-3, 'the first tx segment is the API\'s variance share');
  // outliers by name
  if (adj.outliers.length) assert.match(await text('adjusted-outlier-0'), new RegExp(adj.outliers[0].kind));
  else await tid('adjusted-no-outliers').waitFor();
  await tid('result-adjusted-card').scrollIntoViewIfNeeded();
  await page.evaluate(() => document.querySelector('[data-testid=result-adjusted-card]').scrollIntoView({ block: 'start' }));
  await shot('10-result-adjusted', 'wizard-5-adjusted');
  await page.evaluate(() => document.querySelector('[data-testid=adjusted-budget-chart]').scrollIntoView({ block: 'center' }));
  await shot('11-result-budget');

  // 3D view: not loaded until opened, then viser connects and draws
  assert.equal(await page.locator('[data-testid=viewer-frame]').count(), 0, 'the 3D view is lazy');
  assert.equal(await tid('viewer-fullscreen').getAttribute('href'), `/api/sessions/${sid}/viewer/`);
  await tid('viewer-toggle').click();
  const frame = page.frameLocator('[data-testid=viewer-frame]');
  await frame.locator('canvas').first().waitFor({ timeout: 60_000 });
  await frame.getByText('Connected', { exact: true }).first().waitFor({ timeout: 60_000 });
  const src = await tid('viewer-frame').getAttribute('src');
  assert.equal(new URL(src, svc.base).origin, svc.base, 'same origin');
  await page.evaluate(() => document.querySelector('[data-testid=result-3d]').scrollIntoView({ block: 'start' }));
  const canvasBox = await frame.locator('canvas').first().boundingBox();
  assert.ok(canvasBox && canvasBox.width > 300 && canvasBox.height > 200, 'the canvas fills the frame');
  // The scene arrives over the websocket and is drawn: the middle-left of the canvas (away from
  // viser's control panel on the right, its notices top left and the axes gizmo bottom left) gets
  // contrast; an empty scene is one flat colour there.
  const scene = { x: canvasBox.x + 0.12 * canvasBox.width, y: canvasBox.y + 0.3 * canvasBox.height, width: 0.5 * canvasBox.width, height: 0.55 * canvasBox.height };
  let v = 0;
  for (let k = 0; k < 60 && v <= 100; k++) {
    await page.waitForTimeout(500);
    v = await pngVariance(await page.screenshot({ clip: scene }));
  }
  await page.waitForTimeout(500);
  const path = await shot('12-result-3d', 'wizard-5-3d');
  assert.ok(v > 100, `the 3D scene is drawn (pixel variance ${v.toFixed(1)} in the scene region; ${path})`);
  const full = await pngVariance(await page.screenshot());
  assert.ok(full > 50);

  // audit trail: who / when / what, as the API
  const audit = await api(`/api/sessions/${sid}/audit`);
  assert.ok(audit.length > 0);
  await tid('audit').scrollIntoViewIfNeeded();
  assert.equal(await page.locator('[data-testid^="audit-row-"]').count(), audit.length);
  const row0 = await text('audit-row-0');
  assert.ok(row0.includes(audit[0].what) && row0.includes(audit[0].who), row0);
  // In words, never raw routes or worker ids.
  const whatRows = await page.locator('[data-testid^="audit-what-"]').allTextContents();
  assert.ok(whatRows.every((w) => !w.includes('{session_id}') && !/^(POST|PUT|PATCH|DELETE) /.test(w)), whatRows.join(' | '));
  const who = await page.locator('[data-testid^="audit-who-"]').allTextContents();
  assert.ok(who.every((w) => !/:\d+:/.test(w)), who.join(' | '));
  await page.evaluate(() => document.querySelector('[data-testid=result-audit]').scrollIntoView({ block: 'start' }));
  await shot('13-result-audit');
  assert.deepEqual(pageErrors, []);
});

test('study page: tables equal the API\'s study, tapping a point names calibration and shot', { timeout: 180_000 }, async () => {
  const list = await api('/api/studies');
  const st = list.find((s) => s.name === 'Scene A vs Scene B');
  assert.ok(st, 'the demo study');
  const doc = await api(`/api/studies/${st.id}`);
  await page.goto(`${svc.base}/#/`);
  await tid('nav-studies').click();
  await tid(`study-row-${st.id}`).waitFor();
  await shot('14-studies', 'wizard-studies');
  await tid(`study-open-${st.id}`).click();
  await tid('precision-table').waitFor();
  assert.equal(await text('study-title'), doc.name);

  const cells = async (id) => page.getByTestId(id).locator('td').allTextContents();
  for (const [i, r] of doc.precision_table.entries()) {
    const c = (await cells(`precision-table-row-${i}`)).map((s) => s.trim());
    assert.deepEqual(c, [r.group, String(r.n), fmt(r.rms_translation_mm, 3), fmt(r.rms_rotation_deg, 4),
      fmt(r.max_pair_translation_mm, 3), fmt(r.max_pair_rotation_deg, 4)]);
  }
  for (const [i, r] of doc.accuracy_table.entries()) {
    const c = (await cells(`accuracy-table-row-${i}`)).map((s) => s.trim());
    assert.ok(c[0].startsWith(r.group));
    assert.deepEqual(c.slice(1, 9), [r.e_perp_cm.mean, r.e_perp_cm.rms, r.e_perp_cm.max, r.e_perp_cm.median].map((v) => fmt(v, 3))
      .concat([r.e_px.mean, r.e_px.rms, r.e_px.max, r.e_px.median].map((v) => fmt(v, 2))));
    assert.ok(c[9].startsWith(String(r.n)), `N ${c[9]}`);
    assert.ok(c[10].startsWith(`${fmt(r.within_1cm_percent, 1)} %`), `within 1 cm ${c[10]}`);
  }
  // every point is drawn: three deviation panels, one offset plot, circles of 1 cm and 4 cm
  const nDev = doc.groups.reduce((s, g) => s + g.deviation_scatter.length, 0);
  const nOff = doc.groups.reduce((s, g) => s + g.offset_scatter.length, 0);
  assert.equal(await page.locator('[data-testid^="deviation-xy-pt-"]').count(), nDev);
  assert.equal(await page.locator('[data-testid^="deviation-yz-pt-"]').count(), nDev);
  assert.equal(await page.locator('[data-testid^="offsets-pt-"]').count(), nOff);
  assert.ok(await page.locator('[data-testid="offsets-circle-10"]').count() >= 1);
  assert.ok(await page.locator('[data-testid="offsets-circle-40"]').count() >= 1);
  await page.evaluate(() => document.querySelector('[data-testid=study-precision]').scrollIntoView({ block: 'start' }));
  await shot('15-study-precision', 'wizard-study-precision');

  // tap a deviation point
  const d = await tapFreePoint('deviation-xz-pt-');
  const dp = doc.groups[d.gi].deviation_scatter[d.i];
  await page.waitForSelector('[data-testid="deviation-info"][data-calibration]');
  assert.equal(await tid('deviation-info').getAttribute('data-calibration'), dp.calibration);
  assert.match(await text('deviation-info'), new RegExp(`x ${fmt(dp.x_mm, 2)} mm`));
  // tap an offset point: its calibration and shot
  await page.evaluate(() => document.querySelector('[data-testid=study-accuracy]').scrollIntoView({ block: 'start' }));
  const o = await tapFreePoint('offsets-pt-');
  const op = doc.groups[o.gi].offset_scatter[o.i];
  await page.waitForSelector('[data-testid="offset-info"][data-calibration]');
  assert.equal(await tid('offset-info').getAttribute('data-calibration'), op.calibration);
  assert.equal(await tid('offset-info').getAttribute('data-shot'), String(op.shot));
  assert.equal(await text('offset-info-calibration'), op.calibration);
  assert.equal(await text('offset-info-shot'), `shot ${op.shot + 1}`);
  assert.equal(await tid('offset-info').getAttribute('data-group'), doc.groups[o.gi].name);
  await shot('16-study-tap', 'wizard-study-accuracy');
  // links to the report and plots answer
  for (const id of ['study-report', 'study-plot-precision', 'study-plot-accuracy']) {
    const href = await tid(id).getAttribute('href');
    const r = await fetch(`${svc.base}${href}`);
    assert.equal(r.status, 200, href);
  }
  assert.deepEqual(pageErrors, []);
});

test('a study is created in the browser from sessions picked into groups', { timeout: 120_000 }, async () => {
  const sessions = await api('/api/sessions');
  const byName = (p) => sessions.filter((s) => s.name?.startsWith(p)).map((s) => s.id);
  const a = byName('Scene A');
  const b = byName('Scene B');
  const evalId = sessions.find((s) => s.n_shots > 0).id;
  await page.goto(`${svc.base}/#/studies`);
  await tid('study-new').click();
  await tid('study-name').fill('Browser study');
  await tid('study-group-0-name').fill('A');
  await tid('study-group-1-name').fill('B');
  for (const id of a) await tid(`study-group-0-session-${id}`).check();
  for (const id of b) await tid(`study-group-1-session-${id}`).check();
  await tid('study-group-0-eval').selectOption(String(evalId));
  await tid('study-group-1-eval').selectOption(String(evalId));
  await tid('study-create-submit').click();
  await tid('precision-table').waitFor();
  const id = Number(new URL(page.url()).hash.split('/')[2]);
  const doc = await api(`/api/studies/${id}`);
  assert.equal(doc.name, 'Browser study');
  assert.deepEqual(doc.precision_table.map((r) => [r.group, r.n]), [['A', a.length], ['B', b.length]]);
  assert.equal(doc.accuracy_table.length, 2);
  assert.deepEqual(pageErrors, []);
});

test('planner: Scene A and Scene B side by side, Scene B predicted worse', { timeout: 180_000 }, async () => {
  await page.goto(`${svc.base}/#/`);
  await tid('nav-planner').click();
  await tid('plan-form').waitFor();
  assert.equal(await tid('plan-cand-0-template').inputValue(), 'A');
  assert.equal(await tid('plan-cand-1-template').inputValue(), 'B');
  await tid('plan-scale').fill('0.5');
  await shot('17-planner-form', 'wizard-planner-form');
  await tid('plan-run').click();
  await tid('plan-table').waitFor({ timeout: 120_000 });
  const want = await api('/api/plan', {
    method: 'POST', headers: { 'Content-Type': 'application/json' },
    body: JSON.stringify({ scale: 0.5, corner_sigma_px: 0.1, candidates: [
      { name: 'Scene A', scene: 'A', images_per_link: 2, captures: 3, monte_carlo: 0 },
      { name: 'Scene B', scene: 'B', images_per_link: 2, captures: 3, monte_carlo: 0 }] }),
  });
  const [ca, cb] = want.candidates;
  assert.ok(cb.sigma_translation_mm > ca.sigma_translation_mm, 'the API predicts Scene B worse');
  assert.equal(await text('plan-row-0-sigma-t'), fmt(ca.sigma_translation_mm, 3));
  assert.equal(await text('plan-row-1-sigma-t'), fmt(cb.sigma_translation_mm, 3));
  assert.equal(await text('plan-row-1-sigma-r'), fmt(cb.sigma_rotation_deg, 4));
  await tid('plan-worst-1').waitFor();
  await tid('plan-best-0').waitFor();
  assert.equal(await text('plan-recommendation'), want.recommendation);
  assert.equal(await page.locator('[data-testid^="plan-budget-1-chart-seg-tx-"]').count(), cb.predicted.budget.groups.length);
  await page.evaluate(() => document.querySelector('[data-testid=plan-recommendation-card]').scrollIntoView({ block: 'start' }));
  await shot('18-planner-result', 'wizard-planner');
  // a bad design is refused naming the field; the form does not send it
  await tid('plan-cand-1-mc').fill('51');
  await tid('plan-problems').waitFor();
  assert.match(await text('plan-problems'), /Monte Carlo/);
  assert.ok(await tid('plan-run').isDisabled());
  assert.deepEqual(pageErrors, []);
});

test('print scale of the plates: a row per plate, each estimate within 3 shown σ of the printed size', { timeout: 90_000 }, async () => {
  // Scene A with nest stereo (it ties P0's scale to the tracker), P0 printed 0.37 % small and P2
  // 0.2 % large; scale 0.4 (at 0.3 the corners are too coarse: the estimates miss by 4-8 σ).
  // Asynchronously: a blocked event loop would miss the service closing an idle keep-alive
  // connection, and the bundle upload would then be written into the closed socket (EPIPE).
  const run = promisify(execFile);
  const dir = join(tempDir('chaincal-e2e-scale-'), 'A');
  await run(PYTHON, ['-m', 'chaincal.cli', 'simulate', '--scene', 'A', '--seed', '1', '--out', dir, '--scale', '0.4',
    '--captures', '3', '--images-per-link', '2', '--nest-stereo', '--print-scale', 'P0=0.9963,P2=1.002'], { cwd: ROOT });
  const sj = join(dir, 'session.json');
  const doc = JSON.parse(readFileSync(sj, 'utf8'));
  doc.settings = { ...(doc.settings ?? {}), plate_scale: 'estimate' };
  writeFileSync(sj, JSON.stringify(doc, null, 1));
  const truth = JSON.parse(readFileSync(join(dir, 'truth.json'), 'utf8')).plate_scale;
  const zipBytes = await zipBundle(dir, join(dir, '..', 'bundle.zip'));
  const form = new FormData();
  form.append('file', new Blob([zipBytes]), 'bundle.zip');
  const { session_id: sid } = await api('/api/bundles', { method: 'POST', body: form });
  rmSync(join(dir, '..'), { recursive: true, force: true });

  const tablet = await browser.newContext({ viewport: { width: 768, height: 1024 }, hasTouch: true });
  const pg = await tablet.newPage();
  const errors = [];
  pg.on('pageerror', (e) => errors.push(e.message));
  try {
    // No result yet: the result step offers the run; run it there.
    await pg.goto(`${svc.base}/#/s/${sid}/5`);
    await pg.getByTestId('result-run-button').click();
    const table = pg.getByRole('table', { name: 'Print scale of the plates' });
    await table.waitFor({ timeout: 60_000 });
    assert.equal(await table.getAttribute('data-testid'), 'adjusted-plate-scale');
    const result = await api(`/api/sessions/${sid}/result`);
    const scales = result.adjusted.plate_scale;
    assert.deepEqual(Object.keys(scales).sort(), Object.keys(truth).sort());
    assert.equal(await table.locator('tbody tr').count(), Object.keys(truth).length, 'a row per plate');
    const shown = async (p, c) => (await pg.getByTestId(`adjusted-plate-scale-${p}-${c}`).textContent()).trim();
    const num = (s) => Number(s.replace('\u2212', '-').replace(/[^0-9.+-]/g, ''));
    let estimated = 0;
    for (const p of Object.keys(truth)) {
      const row = pg.getByTestId(`adjusted-plate-scale-${p}`);
      assert.equal(await row.getByRole('rowheader').textContent(), p);
      const status = await shown(p, 'status');
      if (!scales[p].observable) {
        assert.match(status, /^held at (nominal|measured) size/);
        continue;
      }
      estimated += 1;
      assert.equal(status, 'estimated');
      const pct = num(await shown(p, 'pct'));
      const sig = num(await shown(p, 'sigma'));
      assert.ok(sig > 0, `${p}: σ shown`);
      const want = 100 * (truth[p] - 1);
      assert.ok(Math.abs(pct - want) <= 3 * sig, `${p}: shown ${pct} % ± ${sig} %, printed ${want.toFixed(3)} %`);
      // the plate's print-scale warning, if the result has one, beside its row
      const warn = result.checks.find((c) => c.id === 'plates.print_scale' && c.status !== 'pass' && c.field === `plate_scale.${p}`);
      if (warn) assert.equal(await shown(p, 'message'), warn.message);
      else assert.equal(await pg.getByTestId(`adjusted-plate-scale-${p}-badge`).count(), 0);
    }
    assert.ok(estimated >= 2, `nest stereo and print errors: at least two plates estimated (${estimated})`);
    assert.ok(result.checks.some((c) => c.id === 'plates.print_scale' && c.status === 'warn'), 'P0 is printed 0.37 % small: a warning');
    // tablet portrait: the page does not scroll sideways; the table fits its card or scrolls inside it
    await table.scrollIntoViewIfNeeded();
    const over = await pg.evaluate(() => document.documentElement.scrollWidth - document.documentElement.clientWidth);
    assert.ok(over <= 1, `the page is ${over} px wider than the viewport`);
    const box = await table.locator('xpath=..').boundingBox();
    assert.ok(box.x >= 0 && box.x + box.width <= 768 + 0.5, JSON.stringify(box));
    ensureDir(SCREENSHOTS);
    await pg.evaluate(() => document.querySelector('[data-testid=adjusted-plate-scale]').scrollIntoView({ block: 'center' }));
    await pg.screenshot({ path: join(SCREENSHOTS, '19-result-plate-scale-768.png') });
    assert.deepEqual(errors, []);
  } finally {
    await tablet.close();
  }
});

/** The robot history of the demo's robot, the numbers checked against each session's own result
 * (drift = t - t of the first calibration; sigma = its solution_sigma). */
async function historyOfDemoRobot() {
  const rows = await api('/api/sessions');
  // (the newest rows may be sessions other tests of this file imported)
  const robot = rows.find((r) => r.robot.name === 'AMR demo')?.robot;
  assert.ok(robot, 'the demo names its one robot');
  assert.ok(rows.every((r) => r.robot.name === 'AMR demo' || r.robot.name !== robot.name));
  const h = await api(`/api/robots/${robot.id}/history`);
  const demo = rows.filter((r) => r.robot.name === 'AMR demo' && r.latest_result_id !== null);
  assert.equal(h.entries.length, demo.length, 'every computed demo session of the robot is in its history');
  assert.ok(h.entries.length >= 4);
  const first = await api(`/api/sessions/${h.entries[0].session_id}/result`);
  for (const e of h.entries) {
    const r = await api(`/api/sessions/${e.session_id}/result`);
    for (let i = 0; i < 3; i++) {
      assert.ok(Math.abs(e.drift_translation_mm[i] - (r.H_ccs_rcs[i][3] - first.H_ccs_rcs[i][3])) < 1e-9);
      if (r.solution_sigma) assert.ok(Math.abs(e.sigma_translation_mm[i] - r.solution_sigma.translation_mm[i]) < 1e-12);
    }
  }
  return { robot, h };
}

for (const vp of [{ width: 1024, height: 768 }, { width: 768, height: 1024 }]) {
  test(`${vp.width}×${vp.height}: the robot history plots the drift of H_ccs_rcs with sigma bands`, { timeout: 120_000 }, async () => {
    const { robot, h } = await historyOfDemoRobot();
    const c = await browser.newContext({ viewport: vp, hasTouch: true });
    const pg = await c.newPage();
    const errors = [];
    pg.on('pageerror', (e) => errors.push(e.message));
    try {
      // from the sessions list: filter by the robot, then its history
      await pg.goto(`${svc.base}/#/`);
      await pg.getByTestId('sessions-table').waitFor();
      const options = await pg.getByTestId('filter-robot').locator('option').allTextContents();
      assert.equal(options.filter((o) => o === 'AMR demo').length, 1, 'one entry for the robot, whatever its records');
      await pg.getByTestId('filter-robot').selectOption({ label: 'AMR demo' });
      await pg.getByTestId('robot-history-link').tap();
      await pg.getByTestId('screen-robot-history').waitFor();
      assert.match(await pg.getByRole('heading', { level: 1 }).textContent(), /AMR demo/);
      assert.equal(await pg.getByTestId('history-table').locator('tbody tr').count(), h.entries.length);
      for (const e of h.entries) {
        assert.equal((await pg.getByTestId(`history-drift-${e.session_id}`).textContent()).trim(), fmt(e.drift_mm, 2));
      }
      // the plot: a point per calibration and axis, a sigma band where sigma is known
      const withSigma = h.entries.filter((e) => e.sigma_translation_mm).length;
      assert.ok(withSigma >= 1, 'the demo results carry their sigma');
      for (const a of ['x', 'y', 'z']) {
        assert.equal(await pg.locator(`[data-testid^="drift-t-pt-${a}-"]`).count(), h.entries.length);
        assert.equal(await pg.locator(`[data-testid^="drift-t-band-${a}-"]`).count(), withSigma);
      }
      // the band is centred on its point and as tall as 2 sigma on the plot's scale
      const band = await pg.getByTestId('drift-t-band-x-1').boundingBox();
      const pt = await pg.getByTestId('drift-t-pt-x-1').boundingBox();
      assert.ok(Math.abs((band.y + band.height / 2) - (pt.y + pt.height / 2)) < 1.5, JSON.stringify({ band, pt }));
      // it fits the tablet: no sideways scrolling, the plot inside the viewport's width
      const over = await pg.evaluate(() => document.documentElement.scrollWidth - document.documentElement.clientWidth);
      assert.ok(over <= 1, `the page is ${over} px wider than the viewport`);
      const plot = await pg.getByTestId('drift-t').boundingBox();
      assert.ok(plot.x >= 0 && plot.x + plot.width <= vp.width + 0.5 && plot.width > vp.width * 0.5, JSON.stringify(plot));
      ensureDir(SCREENSHOTS);
      await pg.screenshot({ path: join(SCREENSHOTS, `20-robot-history-${vp.width}.png`), fullPage: true });
      // a calibration opens read-only from its row
      await pg.getByTestId(`history-open-${h.entries[1].session_id}`).tap();
      await pg.waitForURL(new RegExp(`#/s/${h.entries[1].session_id}/5\\?view=1$`));
      assert.equal(robot.name, 'AMR demo');
      assert.deepEqual(errors, []);
    } finally {
      await c.close();
    }
  });
}

test('import of a bundle that names no robot: the wizard asks for its name and the session joins that robot', { timeout: 180_000 }, async () => {
  const dir = join(tempDir('chaincal-e2e-unnamed-'), 'b');
  await promisify(execFile)(PYTHON, ['-m', 'chaincal.cli', 'simulate', '--scene', 'A', '--seed', '3', '--scale', '0.2',
    '--out', dir], { cwd: ROOT });
  assert.equal(JSON.parse(readFileSync(join(dir, 'session.json'), 'utf8')).robot.name, undefined, 'a bundle without robot.name');
  const zipPath = join(dir, '..', 'unnamed.zip');
  await zipBundle(dir, zipPath);
  const { robot } = await historyOfDemoRobot();
  const before = (await api(`/api/robots/${robot.id}/history`)).n_sessions;
  await page.goto(`${svc.base}/#/`);
  await tid('sessions-table').waitFor();
  await tid('import-bundle').setInputFiles(zipPath);
  await tid('import-robot-name').waitFor();
  await tid('import-robot-name-input').fill('AMR demo');
  await tid('import-robot-name-ok').tap();
  await tid('import-msg').waitFor();
  const msg = await text('import-msg');
  assert.match(msg, /as session (\d+) \(robot AMR demo\)/);
  const sid = Number(msg.match(/as session (\d+)/)[1]);
  const sess = await api(`/api/sessions/${sid}`);
  assert.equal(sess.robot.name, 'AMR demo');
  assert.equal((await api(`/api/robots/${robot.id}/history`)).n_sessions, before + 1);
  const filtered = await api(`/api/sessions?robot_id=${robot.id}`);
  assert.ok(filtered.some((r) => r.id === sid), 'the robot filter finds the new session');
  rmSync(join(dir, '..'), { recursive: true, force: true });
});

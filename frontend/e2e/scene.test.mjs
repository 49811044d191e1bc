// End-to-end: the 3D scene page that `chaincal export --bundle` writes, in Debian's Chromium at
// 1280×800 (software WebGL). Measured on the rendered pixels: the plates (the page against the same
// page without the plates) span at least a quarter of the view, and the labels (the page against
// the same page without them: one blob of text per label) are as many blobs as labels drawn in the
// view, so no two overlap. Screenshots into test-output/screenshots/ (20-*); CHAINCAL_DOCS_IMG=1
// also refreshes docs/img/scene-page.png.
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { copyFileSync, readdirSync, readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { pathToFileURL } from 'node:url';
import { after, before, test } from 'node:test';
import { chromium } from 'playwright-core';
import { CHROMIUM, PYTHON, ROOT, SCREENSHOTS, coreResult, ensureDir, simulate, tempDir } from './harness.mjs';

const W = 1280;
const H = 800;
let browser;

before(async () => {
  browser = await chromium.launch({
    executablePath: CHROMIUM,
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--use-gl=angle', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
      '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  });
});

after(async () => {
  await browser?.close();
});

/** A screenshot of a scene page once its canvas is drawn and has stopped changing. */
async function render(page, file) {
  await page.goto(pathToFileURL(file).href);
  await page.locator('canvas').first().waitFor({ timeout: 60_000 });
  let prev = null;
  for (let k = 0; k < 40; k++) {
    await page.waitForTimeout(2000);
    const png = await page.screenshot({ timeout: 180_000 }); // software WebGL on a busy machine is slow
    if (prev && png.equals(prev) && (await variance(page, png)) > 50) return png;
    prev = png;
  }
  throw new Error(`${file}: the scene did not settle`);
}

/** Grey-level variance of a PNG, decoded by the browser. */
async function variance(page, png) {
  return page.evaluate(async (b64) => {
    const img = new Image();
    img.src = `data:image/png;base64,${b64}`;
    await img.decode();
    const c = new OffscreenCanvas(img.width, img.height);
    const g = c.getContext('2d');
    g.drawImage(img, 0, 0);
    const d = g.getImageData(0, 0, img.width, img.height).data;
    let s = 0;
    let s2 = 0;
    for (let i = 0; i < d.length; i += 4) {
      const y = 0.299 * d[i] + 0.587 * d[i + 1] + 0.114 * d[i + 2];
      s += y;
      s2 += y * y;
    }
    const n = d.length / 4;
    return s2 / n - (s / n) ** 2;
  }, png.toString('base64'));
}

/**
 * Pixels where two screenshots differ: their bounding box, and the blobs they form after joining
 * pixels up to `join` px apart (the letters of one label), blobs under `minPx` pixels dropped.
 */
async function difference(page, a, b, join, minPx) {
  return page.evaluate(async ([a64, b64, joinPx, minSize]) => {
    const load = async (b64s) => {
      const img = new Image();
      img.src = `data:image/png;base64,${b64s}`;
      await img.decode();
      const c = new OffscreenCanvas(img.width, img.height);
      const g = c.getContext('2d');
      g.drawImage(img, 0, 0);
      return g.getImageData(0, 0, img.width, img.height);
    };
    const A = await load(a64);
    const B = await load(b64);
    const w = A.width;
    const h = A.height;
    const diff = new Uint8Array(w * h);
    let x0 = w, y0 = h, x1 = -1, y1 = -1, n = 0;
    for (let i = 0; i < w * h; i++) {
      const d = Math.abs(A.data[4 * i] - B.data[4 * i]) + Math.abs(A.data[4 * i + 1] - B.data[4 * i + 1])
        + Math.abs(A.data[4 * i + 2] - B.data[4 * i + 2]);
      if (d > 40) {
        diff[i] = 1;
        n++;
        const x = i % w;
        const y = (i - x) / w;
        x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
      }
    }
    // join: a pixel belongs to the mask when a differing pixel lies within joinPx (box dilation)
    const grown = new Uint8Array(w * h);
    for (let y = 0; y < h; y++) {
      for (let x = 0; x < w; x++) {
        if (!diff[y * w + x]) continue;
        for (let yy = Math.max(0, y - joinPx); yy <= Math.min(h - 1, y + joinPx); yy++) {
          grown.fill(1, yy * w + Math.max(0, x - joinPx), yy * w + Math.min(w - 1, x + joinPx) + 1);
        }
      }
    }
    const seen = new Uint8Array(w * h);
    const blobs = [];
    for (let i = 0; i < w * h; i++) {
      if (!grown[i] || seen[i]) continue;
      const stack = [i];
      seen[i] = 1;
      let count = 0, bx0 = w, by0 = h, bx1 = -1, by1 = -1;
      while (stack.length) {
        const j = stack.pop();
        const x = j % w;
        const y = (j - x) / w;
        if (diff[j]) count++;
        bx0 = Math.min(bx0, x); bx1 = Math.max(bx1, x); by0 = Math.min(by0, y); by1 = Math.max(by1, y);
        for (const k of [j - 1, j + 1, j - w, j + w]) {
          if (k >= 0 && k < w * h && !seen[k] && grown[k] && Math.abs((k % w) - x) <= 1) {
            seen[k] = 1;
            stack.push(k);
          }
        }
      }
      if (count >= minSize) blobs.push({ x0: bx0, y0: by0, x1: bx1, y1: by1, n: count });
    }
    return { n, box: n ? { x0, y0, x1, y1 } : null, blobs };
  }, [a.toString('base64'), b.toString('base64'), join, minPx]);
}

test('scene page: framed on the plates, no two labels overlap', { timeout: 600_000 }, async () => {
  const dir = tempDir('chaincal-scene-');
  const bundle = join(dir, 'bundle');
  simulate(bundle, { scene: 'A', seed: 1, scale: 0.25, captures: 3, shots: 10 });
  const result = coreResult(bundle);
  const exp = join(dir, 'export');
  execFileSync(PYTHON, ['-m', 'chaincal.cli', 'export', result, '--bundle', bundle, '--out', exp], { cwd: ROOT, stdio: 'inherit' });
  const scenes = readdirSync(exp).filter((f) => f.endsWith('_scene.html'));
  assert.equal(scenes.length, 1, `chaincal export wrote no scene page: ${readdirSync(exp).join(', ')}`);
  // the same page without plates / without labels, and the label layout the page was built with
  const code = `
import json, sys
from chaincal.bundle import load_bundle
from chaincal.scene3d import build_scene, scene_html
lb = load_bundle(sys.argv[1])
doc = json.load(open(sys.argv[2]))
for hide in ("plates", "labels"):
    open(f"{sys.argv[3]}/no-{hide}.html", "w").write(scene_html(lb.bundle, doc, lb.images, hide=frozenset([hide])))
class Nothing:
    def __getattr__(self, name):
        return lambda *a, **k: None
info = build_scene(Nothing(), lb.bundle, doc, None)
json.dump({"boxes": info["label_boxes_px"], "skipped": info["labels_skipped"], "tcs_arrow": info["tcs_arrow"]},
          open(f"{sys.argv[3]}/layout.json", "w"))
`;
  execFileSync(PYTHON, ['-c', code, bundle, result, dir], { cwd: ROOT, stdio: 'inherit' });
  const layout = JSON.parse(readFileSync(join(dir, 'layout.json'), 'utf8'));

  const ctx = await browser.newContext({ viewport: { width: W, height: H } });
  const page = await ctx.newPage();
  const full = await render(page, join(exp, scenes[0]));
  const noPlates = await render(page, join(dir, 'no-plates.html'));
  const noLabels = await render(page, join(dir, 'no-labels.html'));
  ensureDir(SCREENSHOTS);
  const shotPath = join(SCREENSHOTS, '20-scene-page.png');
  writeFileSync(shotPath, full);
  if (process.env.CHAINCAL_DOCS_IMG === '1') copyFileSync(shotPath, join(ROOT, 'docs/img/scene-page.png'));

  // the plates: where the page differs from the one without them
  const plates = await difference(page, full, noPlates, 0, 1);
  assert.ok(plates.box, 'no plate drawn');
  const area = ((plates.box.x1 - plates.box.x0 + 1) * (plates.box.y1 - plates.box.y0 + 1)) / (W * H);
  console.log(`plates span ${(100 * area).toFixed(1)} % of the ${W}x${H} view (${JSON.stringify(plates.box)}); ${shotPath}`);
  assert.ok(area >= 0.25, `the plates span ${(100 * area).toFixed(1)} % of the view, less than a quarter (${shotPath})`);

  // the labels: one blob of text per label inside the view; two that overlapped would be one
  const labels = await difference(page, full, noLabels, 3, 15);
  const inView = Object.entries(layout.boxes).filter(([, b]) => b[0] >= 0 && b[1] >= 0 && b[2] <= W && b[3] <= H);
  console.log(`labels: ${labels.blobs.length} blobs, ${inView.length} laid out in the view (${inView.map(([t]) => t).join(', ')}); `
    + `left out: ${layout.skipped.join(', ') || 'none'}; TCS arrow: ${layout.tcs_arrow}`);
  assert.ok(inView.length >= 6, `only ${inView.length} labels in the view`);
  assert.equal(labels.blobs.length, inView.length,
    `label blobs ${JSON.stringify(labels.blobs)} vs labels ${JSON.stringify(inView)} (${shotPath})`);
  for (let i = 0; i < labels.blobs.length; i++) {
    for (let j = i + 1; j < labels.blobs.length; j++) {
      const a = labels.blobs[i];
      const b = labels.blobs[j];
      assert.ok(a.x1 < b.x0 || b.x1 < a.x0 || a.y1 < b.y0 || b.y1 < a.y0, `labels overlap: ${JSON.stringify([a, b])}`);
    }
  }
  await ctx.close();
});

// Test harness: a real chaincal service on a free port with a temporary data directory, and
// Debian's Chromium driven by playwright-core (never a downloaded browser).
import { spawn, execFile, execFileSync } from 'node:child_process';
import { existsSync, mkdirSync, mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { createServer } from 'node:net';
import { tmpdir } from 'node:os';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { promisify } from 'node:util';
import { chromium } from 'playwright-core';

export const ROOT = resolve(dirname(fileURLToPath(import.meta.url)), '../..');
export const PYTHON = process.env.CHAINCAL_PYTHON ?? (existsSync(join(ROOT, '.venv/bin/python')) ? join(ROOT, '.venv/bin/python') : 'python3');
export const CHROMIUM = process.env.CHROMIUM_PATH ?? '/usr/bin/chromium';
export const SCREENSHOTS = resolve(ROOT, process.env.CHAINCAL_SCREENSHOTS ?? 'test-output/screenshots');

export function freePort() {
  return new Promise((res, rej) => {
    const s = createServer();
    s.listen(0, '127.0.0.1', () => {
      const p = s.address().port;
      s.close(() => res(p));
    });
    s.on('error', rej);
  });
}

export function tempDir(prefix = 'chaincal-e2e-') {
  return mkdtempSync(join(tmpdir(), prefix));
}

/** Start `python -m chaincal.service serve` (what `chaincal serve` runs) and wait for /api/health. */
export async function startService({ demo = false, env = {} } = {}) {
  const port = await freePort();
  const data = tempDir('chaincal-e2e-data-');
  const args = ['-m', 'chaincal.service', 'serve', '--host', '127.0.0.1', '--port', String(port), '--data', data];
  if (demo) args.push('--demo');
  const proc = spawn(PYTHON, args, { cwd: ROOT, env: { ...process.env, ...env }, stdio: ['ignore', 'pipe', 'pipe'] });
  let log = '';
  proc.stdout.on('data', (b) => { log += b; });
  proc.stderr.on('data', (b) => { log += b; });
  const base = `http://127.0.0.1:${port}`;
  // CHAINCAL_E2E_START_SECONDS: more time on a loaded machine (the demo computes four sessions first)
  const startSeconds = Number(process.env.CHAINCAL_E2E_START_SECONDS ?? 120);
  const deadline = Date.now() + startSeconds * 1000;
  for (;;) {
    if (proc.exitCode !== null) throw new Error(`the service exited (${proc.exitCode}):\n${log}`);
    try {
      const r = await fetch(`${base}/api/health`);
      if (r.ok) break;
    } catch { /* not up yet */ }
    if (Date.now() > deadline) {
      proc.kill('SIGKILL');
      throw new Error(`the service did not start within ${startSeconds} s (CHAINCAL_E2E_START_SECONDS):\n${log}`);
    }
    await new Promise((r) => setTimeout(r, 250));
  }
  return {
    base,
    port,
    data,
    log: () => log,
    async stop() {
      if (proc.exitCode === null) {
        proc.kill('SIGTERM');
        await Promise.race([new Promise((r) => proc.once('exit', r)), new Promise((r) => setTimeout(r, 10_000))]);
        if (proc.exitCode === null) proc.kill('SIGKILL');
      }
      rmSync(data, { recursive: true, force: true });
    },
  };
}

export async function launchBrowser() {
  if (!existsSync(CHROMIUM)) {
    throw new Error(`${CHROMIUM} is missing: apt-get install -y chromium chromium-driver (never a downloaded browser)`);
  }
  // playwright-core gives every launch its own fresh, empty profile directory.
  const browser = await chromium.launch({
    executablePath: CHROMIUM,
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync'],
  });
  return { browser, close: () => browser.close() };
}

/** Render a simulated bundle with chaincal.simulate (scale 0.25 keeps it quick). */
export function simulate(outDir, { scene = 'A', seed = 1, scale = 0.25, captures = 1, shots = 0, shotImages = true, nestStereo = false, imagesPerLink = 1 } = {}) {
  const py = (b) => (b ? 'True' : 'False');
  const code = `
from chaincal.simulate import simulate_scene
simulate_scene(${JSON.stringify(scene)}, ${seed}, ${JSON.stringify(outDir)}, scale=${scale}, captures=${captures}, shots=${shots}${shots ? `, shot_images=${py(shotImages)}` : ''}, nest_stereo=${py(nestStereo)}, images_per_link=${imagesPerLink})
`;
  execFileSync(PYTHON, ['-c', code], { cwd: ROOT, stdio: 'inherit' });
}

/** H_ccs_rcs of the core pipeline on a bundle folder: `chaincal.cli run DIR --out r.json`. */
export function coreResult(bundleDir) {
  const out = join(tempDir('chaincal-core-'), 'result.json');
  execFileSync(PYTHON, ['-m', 'chaincal.cli', 'run', bundleDir, '--out', out], { cwd: ROOT, stdio: 'inherit' });
  return out;
}

export function ensureDir(d) {
  mkdirSync(d, { recursive: true });
  return d;
}

const ZIP_SCRIPT = `
import pathlib, sys, zipfile
src = pathlib.Path(sys.argv[1])
with zipfile.ZipFile(sys.argv[2], "w") as z:
    for p in sorted(src.rglob("*")):
        if p.is_file() and p.name != "truth.json":
            z.write(p, p.relative_to(src).as_posix())
`;

/** A bundle folder as the zip an operator uploads (without truth.json); returns its bytes.
 * Asynchronous: a synchronous child process blocks Node long enough for the service to close
 * an idle keep-alive connection that the next fetch then writes into (EPIPE). */
export async function zipBundle(dir, out = join(tempDir('chaincal-zip-'), 'bundle.zip')) {
  await promisify(execFile)(PYTHON, ['-c', ZIP_SCRIPT, dir, out]);
  return readFileSync(out);
}

/** The two tablet viewports every wizard test runs at (landscape and portrait). */
export const VIEWPORTS = [{ width: 1024, height: 768 }, { width: 768, height: 1024 }];

/** `api(path, init)` against `base`: the parsed JSON (null for 204); any other status fails the
 * test with the service's answer. */
export function apiClient(base) {
  return async (path, init) => {
    const r = await fetch(`${base}${path}`, init);
    if (!r.ok) throw new Error(`${path}: HTTP ${r.status} ${await r.clone().text()}`);
    return r.status === 204 ? null : r.json();
  };
}

/** Wait until the session has at least `n` jobs and all of them have ended; returns them. */
export async function waitJobs(api, sessionId, n, pollMs = 250) {
  for (let i = 0; i < 600; i++) {
    const jobs = await api(`/api/jobs?session_id=${sessionId}`);
    if (jobs.length >= n && jobs.every((j) => j.state === 'succeeded' || j.state === 'failed')) return jobs;
    await new Promise((r) => setTimeout(r, pollMs));
  }
  throw new Error(`the jobs of session ${sessionId} did not finish`);
}

/** One test file's cell: a simulated Scene bundle (folder `dir`, its session.json as `bundle`,
 * its upload zip as `zip`), a running service `svc`, a browser `br` and `api`. End it with
 * `stopCell`. */
export async function startCell(prefix, simOptions) {
  const dir = join(tempDir(prefix), simOptions.scene ?? 'A');
  simulate(dir, simOptions);
  const bundle = JSON.parse(readFileSync(join(dir, 'session.json'), 'utf8'));
  const zip = await zipBundle(dir);
  const svc = await startService();
  const br = await launchBrowser();
  return { dir, bundle, zip, svc, br, api: apiClient(svc.base) };
}

export async function stopCell(cell) {
  await cell?.br?.close();
  await cell?.svc?.stop();
  if (cell?.dir) rmSync(cell.dir, { recursive: true, force: true });
}

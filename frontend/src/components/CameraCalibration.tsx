/** Calibrate a camera here from images of a ChArUco plate (POST /api/cameras/calibrate): the RMS,
 * each image's error and corner count, and a map of where the corners fell on the sensor. Four
 * images are the least the service accepts; ten or more, tilted and covering the whole image, are
 * recommended. "Use" copies the intrinsics into the camera form. */
import { useState } from 'react';
import { request, messageOf } from '../api/client';
import type { components } from '../api/schema';
import { DICTIONARY_SIZES } from '../lib/plates';
import { fmt, parseNumber } from '../lib/units';
import { FileButton, Msg, TextField } from './ui';

type S = components['schemas'];
export type CameraCalibrated = S['CameraCalibrated'];
export type CalibrationImage = S['CalibrationImage'];
type PlateSpec = S['PlateSpec'];
type CameraSpec = S['CameraSpec'];

export const MIN_IMAGES = 4;
export const RECOMMENDED_IMAGES = 10;

export interface PlateOption {
  name: string;
  spec: PlateSpec | null;
}

export function calibrateCamera(files: File[], plate: PlateSpec, opts: { name: string; store?: boolean; fixK3?: boolean }): Promise<CameraCalibrated> {
  const form = new FormData();
  for (const f of files) form.append('files', f, f.name);
  form.append('plate', JSON.stringify(plate));
  form.append('name', opts.name);
  if (opts.store) form.append('store', 'true');
  if (opts.fixK3) form.append('fix_k3', 'true');
  return request<CameraCalibrated>('/api/cameras/calibrate', { form });
}

/** Distinct colours for the images on the corner map. */
export function imageColour(i: number, n: number): string {
  const hue = Math.round((i * 360) / Math.max(n, 1) + 200) % 360;
  return `hsl(${hue} 75% 42%)`;
}

interface CustomPlate {
  sx: string;
  sy: string;
  square: string;
  marker: string;
  dictionary: string;
  first: string;
}

function customSpec(p: CustomPlate): PlateSpec | string {
  const sx = parseNumber(p.sx);
  const sy = parseNumber(p.sy);
  const sq = parseNumber(p.square);
  const mk = parseNumber(p.marker);
  const first = parseNumber(p.first);
  if (sx === null || sy === null || !Number.isInteger(sx) || !Number.isInteger(sy) || sx < 2 || sy < 2) return 'squares: at least 2 × 2 whole squares';
  if (sq === null || sq <= 0) return 'the square size must be a positive number [mm]';
  if (mk === null || mk <= 0 || mk >= sq) return 'the marker must be smaller than the square';
  if (first === null || !Number.isInteger(first) || first < 0) return 'the first marker id is a whole number ≥ 0';
  return { kind: 'charuco', squares: [sx, sy], square_mm: sq, marker_mm: mk, dictionary: p.dictionary, first_marker_id: first, legacy_pattern: false };
}

export function CameraCalibration(props: {
  /** Cameras of the session by key (aux, robot, ...) with their titles. */
  cameras: { key: string; title: string }[];
  plates: PlateOption[];
  disabled?: boolean;
  onUse: (cameraKey: string, camera: CameraSpec, source: string, stored: S['CameraOut'] | null) => void;
}) {
  const tid = (s: string) => `calib-${s}`;
  const [open, setOpen] = useState(false);
  const [target, setTarget] = useState<string>(props.cameras[0]?.key ?? 'aux');
  const k = props.cameras.some((c) => c.key === target) ? target : props.cameras[0]?.key ?? target;
  const [plateChoice, setPlateChoice] = useState<string>(props.plates.find((p) => p.spec)?.name ?? '__custom');
  const [custom, setCustom] = useState<CustomPlate>({ sx: '5', sy: '7', square: '40', marker: '20', dictionary: 'DICT_6X6_250', first: '0' });
  const [files, setFiles] = useState<File[]>([]);
  const [store, setStore] = useState(false);
  const [fixK3, setFixK3] = useState(false);
  const [name, setName] = useState('');
  const [busy, setBusy] = useState(false);
  const [error, setError] = useState<string | null>(null);
  const [result, setResult] = useState<CameraCalibrated | null>(null);
  const [used, setUsed] = useState(false);

  const chosen = props.plates.find((p) => p.name === plateChoice);
  const spec: PlateSpec | string = plateChoice === '__custom' || !chosen ? customSpec(custom) : (chosen.spec ?? `complete plate ${chosen.name} first`);
  const problems: string[] = [];
  if (typeof spec === 'string') problems.push(spec);
  if (files.length < MIN_IMAGES) problems.push(`choose at least ${MIN_IMAGES} images of the plate (${files.length} chosen; ${RECOMMENDED_IMAGES} or more recommended)`);

  const run = async () => {
    if (typeof spec === 'string') return;
    setBusy(true);
    setError(null);
    setResult(null);
    setUsed(false);
    try {
      setResult(await calibrateCamera(files, spec, { name: name.trim() || k, store, fixK3 }));
    } catch (e) {
      setError(messageOf(e));
    } finally {
      setBusy(false);
    }
  };

  if (!open) {
    return (
      <div className="row" style={{ marginBottom: '0.4rem' }}>
        <button type="button" className="btn" data-testid={tid('open')} disabled={props.disabled} onClick={() => setOpen(true)}>
          Calibrate a camera from images of a plate…
        </button>
      </div>
    );
  }

  return (
    <fieldset className="fieldset" data-testid={tid('panel')} disabled={props.disabled}>
      <legend>Calibrate a camera from images of a plate</legend>
      <p className="hint">
        Take {RECOMMENDED_IMAGES} or more sharp images of one flat ChArUco plate with this camera at its working focus: tilt the plate by 20–45° and move it to every part of the image, corners included. At least {MIN_IMAGES} are needed.
      </p>
      <div className="grid" style={{ gridTemplateColumns: 'repeat(auto-fit, minmax(min(100%, 200px), 1fr))' }}>
        <label className="field">
          <span className="lbl">Camera</span>
          <select data-testid={tid('camera')} value={k} onChange={(e) => { setTarget(e.target.value); setUsed(false); }}>
            {props.cameras.map((c) => <option key={c.key} value={c.key}>{c.title} — “{c.key}”</option>)}
          </select>
        </label>
        <label className="field">
          <span className="lbl">Calibration plate</span>
          <select data-testid={tid('plate')} value={plateChoice} onChange={(e) => setPlateChoice(e.target.value)}>
            {props.plates.map((p) => <option key={p.name} value={p.name} disabled={!p.spec}>Plate {p.name}{p.spec ? ` (${p.spec.squares[0]}×${p.spec.squares[1]}, ${p.spec.square_mm} mm)` : ' (incomplete)'}</option>)}
            <option value="__custom">Another plate (enter it)</option>
          </select>
        </label>
        <TextField label="Camera name (catalogue, source)" value={name} placeholder={k} testid={tid('name')} onChange={setName} />
      </div>
      {plateChoice === '__custom' && (
        <div className="grid" style={{ gridTemplateColumns: 'repeat(auto-fit, minmax(min(100%, 110px), 1fr))', marginTop: '0.4rem' }}>
          <TextField label="Squares x" numeric value={custom.sx} testid={tid('sx')} onChange={(v) => setCustom({ ...custom, sx: v })} />
          <TextField label="Squares y" numeric value={custom.sy} testid={tid('sy')} onChange={(v) => setCustom({ ...custom, sy: v })} />
          <TextField label="Square [mm]" numeric value={custom.square} testid={tid('square')} onChange={(v) => setCustom({ ...custom, square: v })} />
          <TextField label="Marker [mm]" numeric value={custom.marker} testid={tid('marker')} onChange={(v) => setCustom({ ...custom, marker: v })} />
          <label className="field">
            <span className="lbl">Dictionary</span>
            <select value={custom.dictionary} data-testid={tid('dict')} onChange={(e) => setCustom({ ...custom, dictionary: e.target.value })}>
              {Object.keys(DICTIONARY_SIZES).map((d) => <option key={d} value={d}>{d}</option>)}
            </select>
          </label>
          <TextField label="First marker id" numeric value={custom.first} testid={tid('first')} onChange={(v) => setCustom({ ...custom, first: v })} />
        </div>
      )}
      <div className="row" style={{ alignItems: 'center', marginTop: '0.5rem' }}>
        <FileButton label={files.length ? 'Choose other images' : 'Choose images'} multiple accept="image/png,image/jpeg,image/tiff,image/bmp,.png,.jpg,.jpeg,.tif,.tiff,.bmp" testid={tid('files')} disabled={props.disabled || busy} onFiles={(f) => { setFiles(f); setResult(null); setError(null); }} />
        <span className="hint" data-testid={tid('count')}>
          {files.length ? `${files.length} image${files.length === 1 ? '' : 's'} chosen` : 'no images chosen'}
          {files.length > 0 && files.length < RECOMMENDED_IMAGES ? ` — ${RECOMMENDED_IMAGES} or more are recommended` : ''}
        </span>
      </div>
      <div className="row" style={{ alignItems: 'center' }}>
        <label className="check">
          <input type="checkbox" checked={store} data-testid={tid('store')} onChange={(e) => setStore(e.target.checked)} />
          Store in the camera catalogue
        </label>
        <label className="check">
          <input type="checkbox" checked={fixK3} data-testid={tid('fixk3')} onChange={(e) => setFixK3(e.target.checked)} />
          Fix k3 = 0 (few or central views)
        </label>
        <span className="spacer" />
        <button type="button" className="btn" onClick={() => setOpen(false)} disabled={busy}>Close</button>
        <button type="button" className="btn primary" data-testid={tid('run')} disabled={busy || problems.length > 0} onClick={run}>
          {busy ? 'Calibrating…' : 'Calibrate'}
        </button>
      </div>
      {problems.length > 0 && files.length > 0 && <p className="hint" data-testid={tid('problems')}>{problems.join('; ')}</p>}
      {error && <Msg kind="error" testid={tid('error')}>{error}</Msg>}
      {result && (
        <CalibrationResult
          result={result}
          testid={tid('result')}
          used={used}
          onUse={() => {
            props.onUse(k, result.camera, result.camera.source ?? `calibrated (${result.name})`, result.stored ?? null);
            setUsed(true);
          }}
          cameraKey={k}
        />
      )}
    </fieldset>
  );
}

function CalibrationResult(props: { result: CameraCalibrated; testid: string; cameraKey: string; used: boolean; onUse: () => void }) {
  const r = props.result;
  const t = (s: string) => `${props.testid}-${s}`;
  const [focus, setFocus] = useState<number | null>(null);
  const K = r.camera.K;
  const sd = r.intrinsics_std;
  const good = r.rms_px < 0.5;
  return (
    <div data-testid={props.testid} style={{ marginTop: '0.5rem' }}>
      <Msg kind={good && r.warnings.length === 0 ? 'ok' : good ? 'info' : 'warn'} testid={t('summary')}>
        <strong data-testid={t('rms')}>RMS {fmt(r.rms_px, 3)} px</strong> from {r.n_used} of {r.n_images} images ({r.n_corners} corners); {r.camera.width}×{r.camera.height} px; sensor coverage {Math.round(r.coverage * 100)} %.
        {r.stored ? ` Stored in the catalogue as “${r.stored.name}” (id ${r.stored.id}).` : ''}
      </Msg>
      {r.warnings.length > 0 && (
        <ul className="missing" data-testid={t('warnings')}>
          {r.warnings.map((w) => <li key={w}>{w}</li>)}
        </ul>
      )}
      <div className="table-wrap">
        <table className="data" data-testid={t('intrinsics')}>
          <thead>
            <tr><th>Intrinsics</th><th>fx</th><th>fy</th><th>cx</th><th>cy</th></tr>
          </thead>
          <tbody>
            <tr><td>value [px]</td><td>{fmt(K[0][0], 2)}</td><td>{fmt(K[1][1], 2)}</td><td>{fmt(K[0][2], 2)}</td><td>{fmt(K[1][2], 2)}</td></tr>
            <tr><td>± 1σ [px]</td><td>{fmt(sd.fx, 2)}</td><td>{fmt(sd.fy, 2)}</td><td>{fmt(sd.cx, 2)}</td><td>{fmt(sd.cy, 2)}</td></tr>
          </tbody>
        </table>
      </div>
      <p className="hint" style={{ overflowWrap: 'anywhere' }}>Distortion k1, k2, p1, p2, k3: {(r.camera.dist ?? []).map((v) => fmt(v, 5)).join(', ')}</p>
      <div className="row" style={{ marginBottom: '0.5rem' }}>
        <button type="button" className="btn primary" data-testid={t('use')} onClick={props.onUse}>
          {props.used ? `Used for “${props.cameraKey}” ✓` : `Use these intrinsics for “${props.cameraKey}”`}
        </button>
      </div>
      <div className="grid two">
        <div className="table-wrap">
          <table className="data" data-testid={t('table')}>
            <thead>
              <tr><th>Image</th><th>Corners</th><th>RMS [px]</th><th>Max [px]</th><th>Tilt [°]</th><th>Distance [mm]</th></tr>
            </thead>
            <tbody>
              {r.images.map((im, i) => (
                <tr
                  key={`${im.image}-${i}`}
                  data-testid={t(`row-${i}`)}
                  className={im.used ? undefined : 'fail'}
                  onMouseEnter={() => setFocus(i)}
                  onMouseLeave={() => setFocus(null)}
                  onClick={() => setFocus(focus === i ? null : i)}
                  style={{ cursor: 'pointer' }}
                >
                  <td style={{ overflowWrap: 'break-word' }}>
                    <span style={{ display: 'inline-flex', alignItems: 'center', gap: 6 }}>
                      <span aria-hidden="true" style={{ flex: 'none', width: 10, height: 10, borderRadius: 5, background: imageColour(i, r.images.length) }} />
                      {im.image}
                    </span>
                    {!im.used && im.reason ? <div className="hint">left out: {im.reason}</div> : null}
                  </td>
                  <td>{im.n_corners}</td>
                  <td>{im.rms_px === null || im.rms_px === undefined ? '—' : fmt(im.rms_px, 3)}</td>
                  <td>{im.max_px === null || im.max_px === undefined ? '—' : fmt(im.max_px, 2)}</td>
                  <td>{im.tilt_deg === null || im.tilt_deg === undefined ? '—' : fmt(im.tilt_deg, 0)}</td>
                  <td>{im.distance_mm === null || im.distance_mm === undefined ? '—' : fmt(im.distance_mm, 0)}</td>
                </tr>
              ))}
            </tbody>
          </table>
        </div>
        <CornerMap result={r} focus={focus} testid={t('map')} />
      </div>
    </div>
  );
}

/** Where the corners of every image fell on the sensor (full-resolution pixels, OpenCV convention:
 * the viewBox [-0.5, -0.5, W, H] is the sensor outline), with the 8 × 6 coverage grid. */
export function CornerMap(props: { result: CameraCalibrated; focus: number | null; testid: string }) {
  const { width: W, height: H } = props.result.camera;
  const n = props.result.images.length;
  const r = Math.max(W, H) / 160;
  const gx = 8;
  const gy = 6;
  return (
    <figure style={{ margin: 0, minWidth: 0 }}>
      <svg
        data-testid={props.testid}
        viewBox={`${-0.5 - r * 2} ${-0.5 - r * 2} ${W + r * 4} ${H + r * 4}`}
        style={{ width: '100%', height: 'auto', background: '#fafbfc', border: '1px solid var(--line)', borderRadius: 6 }}
        role="img"
        aria-label={`Corners of ${n} images on the ${W} × ${H} px sensor`}
      >
        {Array.from({ length: gx - 1 }, (_, i) => (
          <line key={`gx${i}`} x1={((i + 1) * W) / gx - 0.5} y1={-0.5} x2={((i + 1) * W) / gx - 0.5} y2={H - 0.5} stroke="#e1e5ea" strokeWidth={r * 0.25} />
        ))}
        {Array.from({ length: gy - 1 }, (_, i) => (
          <line key={`gy${i}`} x1={-0.5} y1={((i + 1) * H) / gy - 0.5} x2={W - 0.5} y2={((i + 1) * H) / gy - 0.5} stroke="#e1e5ea" strokeWidth={r * 0.25} />
        ))}
        <rect data-testid={`${props.testid}-sensor`} x={-0.5} y={-0.5} width={W} height={H} fill="none" stroke="#15202b" strokeWidth={r * 0.4} />
        {props.result.images.map((im, i) => (
          <g key={`${im.image}-${i}`} data-image={im.image} opacity={props.focus === null || props.focus === i ? 1 : 0.15}>
            {im.corners_px.map(([x, y], j) => (
              <circle key={j} cx={x} cy={y} r={r} fill={im.used ? imageColour(i, n) : 'none'} stroke={im.used ? 'none' : imageColour(i, n)} strokeWidth={r * 0.3} />
            ))}
          </g>
        ))}
      </svg>
      <figcaption className="hint">
        Corners on the {W} × {H} px sensor, one colour per image ({props.result.n_corners} corners). Cover the edges and corners of the image: distortion is only measured where corners fell.
      </figcaption>
    </figure>
  );
}

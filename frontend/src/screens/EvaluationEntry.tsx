/** Evaluation entry helpers: where the current calibration puts the reference point in a shot
 * (to aim the zoom and flag a unit slip), and pixel coordinates typed or imported from CSV. */
import { useEffect, useState } from 'react';
import { api } from '../api/service';
import { FileButton, Msg, TextField } from '../components/ui';
import type { Mat4 } from '../lib/pose';
import { predictShotPixel, robotPoseFromReflector, type V3 } from '../lib/project';
import { parseNumber, toMm } from '../lib/units';
import { useWizard } from '../state/context';
import { cameraSpec, robotPose, tryVec3 } from '../state/convert';
import { robotCameraKey, type ShotDraft, type WizardState } from '../state/wizard';

/** The predicted pixel of the reference point in a shot from the latest result, or null. */
export function predictedPixel(state: WizardState, s: ShotDraft): [number, number] | null {
  const H = (state.result as { H_ccs_rcs?: Mat4 } | null)?.H_ccs_rcs;
  const p = tryVec3(state.evaluation.reference, state.evaluation.unit);
  const pose = (() => { try { return robotPose(s.pose, 'pose'); } catch { return null; } })();
  const cam = state.setup.cameras.find((c) => c.key === robotCameraKey(state));
  if (!H || !p || !pose || !cam) return null;
  let H_tcs_rcs: Mat4;
  if ('H_tcs_rcs' in pose) H_tcs_rcs = pose.H_tcs_rcs;
  else if ('yaw_deg' in pose) {
    const r = state.setup.reflectorRcs.map((x) => parseNumber(x));
    if (r.some((x) => x === null)) return null;
    H_tcs_rcs = robotPoseFromReflector(pose.reflector_tcs, pose.yaw_deg, r.map((x) => toMm(x!, state.setup.reflectorUnit)) as V3);
  } else return null; // an IMU heading needs the heading alignment of the run
  try {
    const spec = cameraSpec(cam);
    return predictShotPixel(H, H_tcs_rcs, p, { K: spec.K, dist: spec.dist, width: spec.width, height: spec.height });
  } catch {
    return null;
  }
}

export function inImage(state: WizardState, uv: [number, number] | null): boolean {
  const cam = state.setup.cameras.find((c) => c.key === robotCameraKey(state));
  const w = parseNumber(cam?.width ?? '');
  const h = parseNumber(cam?.height ?? '');
  return !!uv && w !== null && h !== null && uv[0] >= 0 && uv[1] >= 0 && uv[0] < w && uv[1] < h;
}

/** Pixel coordinates from CSV text: per line "shot, x, y" (shot numbered from 1) or "x, y" in order. */
export function parsePixelCsv(text: string): { rows: { shot: number; point: [number, number] }[]; errors: string[] } {
  const rows: { shot: number; point: [number, number] }[] = [];
  const errors: string[] = [];
  let order = 0;
  text.split(/\r?\n/).forEach((line, i) => {
    // ";" separates the cells (a European export): a comma is then the decimal comma.
    const parts = line.includes(';')
      ? line.trim().split(/[;\t]+/).map((x) => x.trim().replace(/^([+-]?\d+),(\d+)$/, '$1.$2')).filter(Boolean)
      : line.trim().split(/[\s,\t]+/).filter(Boolean);
    if (!parts.length || line.trim().startsWith('#')) return;
    const nums = parts.map((x) => parseNumber(x));
    if (nums.some((x) => x === null)) {
      if (i === 0) return; // a header line
      errors.push(`line ${i + 1}: "${line.trim()}" is not "shot, x, y" or "x, y"`);
      return;
    }
    if (nums.length === 3 && Number.isInteger(nums[0]) && nums[0]! >= 1) rows.push({ shot: nums[0]! - 1, point: [nums[1]!, nums[2]!] });
    else if (nums.length === 2) rows.push({ shot: order, point: [nums[0]!, nums[1]!] });
    else {
      errors.push(`line ${i + 1}: give "shot, x, y" (shot from 1) or "x, y"`);
      return;
    }
    order += 1;
  });
  return { rows, errors };
}

export function PixelImport() {
  const { state, dispatch, refresh } = useWizard();
  const [text, setText] = useState('');
  const [note, setNote] = useState<string | null>(null);
  const [errors, setErrors] = useState<string[]>([]);
  const apply = async () => {
    const { rows, errors: errs } = parsePixelCsv(text);
    const shots = state.evaluation.shots;
    const bad = rows.filter((r) => r.shot >= shots.length).map((r) => `shot ${r.shot + 1} does not exist (there are ${shots.length})`);
    setErrors([...errs, ...bad]);
    let n = 0;
    for (const r of rows) {
      const s = shots[r.shot];
      if (!s) continue;
      const stored = s.itemId ?? s.image?.itemId;
      if (stored) await api.patchShot(state.sessionId!, { index: s.itemIndex ?? s.image?.itemIndex ?? r.shot, id: stored }, { point_px: r.point });
      else dispatch({ type: 'setShot', id: s.id, patch: { point: r.point } });
      n += 1;
    }
    if (rows.some((r) => shots[r.shot]?.itemId || shots[r.shot]?.image?.itemId)) await refresh();
    setNote(`${n} pixel position${n === 1 ? '' : 's'} applied.`);
  };
  return (
    <details className="fieldset" data-testid="pixel-import">
      <summary style={{ minHeight: 44, display: 'flex', alignItems: 'center', cursor: 'pointer', fontWeight: 600 }}>Import pixel coordinates (CSV)</summary>
      <div className="row" style={{ margin: '0.5rem 0' }}>
        <FileButton label="Choose CSV file" accept=".csv,.txt,text/csv,text/plain" testid="pixel-file" onFiles={async ([f]) => setText(await f.text())} />
      </div>
      <label className="field">
        <span className="lbl">…or paste lines “shot, x, y” (shot from 1) or “x, y” in shot order, pixels in the OpenCV convention</span>
        <textarea value={text} data-testid="pixel-paste" onChange={(e) => setText(e.target.value)} />
      </label>
      {errors.map((e, i) => <Msg key={i} kind="warn">{e}</Msg>)}
      {note && <Msg kind="ok" testid="pixel-import-note">{note}</Msg>}
      <button type="button" className="btn primary" data-testid="pixel-apply" disabled={!text.trim() || state.readOnly} onClick={() => void apply()}>Use these coordinates</button>
    </details>
  );
}

/** A typed pixel coordinate: the text is kept while typing, the number is sent when it parses. */
export function PixelField(props: { label: string; value: number | undefined; disabled?: boolean; testid: string; onChange: (t: string) => void }) {
  const [text, setText] = useState(props.value !== undefined ? String(props.value) : '');
  const shown = props.value !== undefined ? props.value : null;
  useEffect(() => {
    if (shown !== null && parseNumber(text) !== shown) setText(String(Math.round(shown * 1000) / 1000));
    // eslint-disable-next-line react-hooks/exhaustive-deps
  }, [shown]);
  return (
    <TextField label={props.label} numeric value={text} disabled={props.disabled} testid={props.testid} width="10rem"
      onChange={(t) => { setText(t); props.onChange(t); }} />
  );
}

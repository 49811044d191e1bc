/** Step 4: the reference point's tracker reading; evaluation shots (image, robot pose, the image
 * point tapped on a zoomable crop, optionally refined to a circular mark's centre); e_perp and
 * e_px per shot and the offset scatter plot, as the paper defines them (Eqs. 2, 3). */
import { useState } from 'react';
import { messageOf } from '../api/client';
import { api } from '../api/service';
import { OffsetScatter } from '../components/charts';
import { PointPicker } from '../components/images';
import { PoseFields } from '../components/PoseFields';
import { RunPanel } from '../components/RunPanel';
import { Badge, Card, FileButton, LengthUnitSelect, Msg, MissingList, Vec3Field } from '../components/ui';
import { ChecksList } from '../components/truth';
import { fmt, parseNumber } from '../lib/units';
import { useWizard } from '../state/context';
import { robotPose, stepStatus, tryPose, tryVec3 } from '../state/convert';
import { checksOfStep } from '../state/truth';
import { robotCameraKey, type ShotDraft } from '../state/wizard';
import { IMAGE_ACCEPT } from './ChainStep';
import { poseIn } from './CaptureStep';
import { inImage, PixelField, PixelImport, predictedPixel } from './EvaluationEntry';
import { useAction } from '../components/useAction';

export { parsePixelCsv, predictedPixel } from './EvaluationEntry';

interface EvalShot { shot?: number; e_perp_mm: number; e_px: number; delta_px: [number, number] }
interface EvalSummary { e_perp_mm?: { mean: number; rms: number; max: number; median: number }; e_px?: { mean: number; rms: number; max: number; median: number }; n?: number; n_within_10mm?: number; percent_within_10mm?: number }

export function evaluationOf(result: unknown): { shots: EvalShot[]; summary: EvalSummary | null } | null {
  const ev = (result as { evaluation?: { shots?: EvalShot[]; summary?: EvalSummary } } | null)?.evaluation;
  if (!ev || !ev.shots) return null;
  return { shots: ev.shots, summary: ev.summary ?? null };
}

export function EvaluationTable(props: { result: unknown; testid: string }) {
  const ev = evaluationOf(props.result);
  if (!ev || !ev.shots.length) return <p className="muted">No evaluation in the latest result.</p>;
  const s = ev.summary;
  return (
    <div className="grid two">
      <div>
        <div className="table-wrap">
          <table className="data" data-testid={props.testid}>
            <thead><tr><th>Shot</th><th>e_perp [mm]</th><th>e_px [px]</th><th>dx [px]</th><th>dy [px]</th></tr></thead>
            <tbody>
              {ev.shots.map((x, i) => (
                <tr key={i} data-testid={`${props.testid}-row-${i}`}>
                  <td>{(x.shot ?? i) + 1}</td><td>{fmt(x.e_perp_mm, 2)}</td><td>{fmt(x.e_px, 2)}</td><td>{fmt(x.delta_px?.[0], 2)}</td><td>{fmt(x.delta_px?.[1], 2)}</td>
                </tr>
              ))}
            </tbody>
            {s?.e_perp_mm && (
              <tfoot>
                <tr><td>mean</td><td>{fmt(s.e_perp_mm.mean, 2)}</td><td>{fmt(s.e_px?.mean, 2)}</td><td></td><td></td></tr>
                <tr><td>RMS</td><td>{fmt(s.e_perp_mm.rms, 2)}</td><td>{fmt(s.e_px?.rms, 2)}</td><td></td><td></td></tr>
                <tr><td>max</td><td>{fmt(s.e_perp_mm.max, 2)}</td><td>{fmt(s.e_px?.max, 2)}</td><td></td><td></td></tr>
                <tr><td>median</td><td>{fmt(s.e_perp_mm.median, 2)}</td><td>{fmt(s.e_px?.median, 2)}</td><td></td><td></td></tr>
              </tfoot>
            )}
          </table>
        </div>
        {s?.n !== undefined && <p data-testid={`${props.testid}-within`}>{s.n_within_10mm} of {s.n} shots within 10 mm ({fmt(s.percent_within_10mm, 0)} %).</p>}
        <p className="hint">e_perp: distance of the reference point from the line of sight through the tapped pixel (Eq. 2); e_px: image distance of the projected reference point to the tapped one (Eq. 3); (dx, dy) = projected − tapped.</p>
      </div>
      <div>
        <OffsetScatter testid={`${props.testid}-scatter`} points={ev.shots.map((x, i) => ({ dx: x.delta_px?.[0] ?? 0, dy: x.delta_px?.[1] ?? 0, label: `shot ${(x.shot ?? i) + 1}` }))} />
      </div>
    </div>
  );
}

export function EvaluationStep() {
  const { state, dispatch, detail, refresh } = useWizard();
  const ro = state.readOnly;
  const ev = state.evaluation;
  const [refError, setRefError] = useState<string | null>(null);
  const [refSaved, setRefSaved] = useState(false);
  const status = stepStatus(state, 4);
  const serverRef = detail?.evaluation?.reference_point_tcs ?? null;
  const unsentShots = ev.shots.filter((s) => !s.itemId && !s.image?.itemId && !s.id.startsWith('srv-'));
  // A value the service would flag, shown before the run: no shot sees the reference point.
  const hasH = !!(state.result as { H_ccs_rcs?: unknown } | null)?.H_ccs_rcs;
  const predictable = ev.shots.filter((s) => { const p = tryPose(s.pose); return !!p && !('imu_yaw_deg' in p); });
  const unitSlip = hasH && !!tryVec3(ev.reference, ev.unit) && predictable.length > 0
    && predictable.every((s) => !inImage(state, predictedPixel(state, s)));
  const saveRef = async () => {
    setRefError(null);
    setRefSaved(false);
    try {
      if (!ev.unit) throw new Error('choose the unit of the reference point');
      const v = ev.reference.map((t) => parseNumber(t));
      if (v.some((x) => x === null)) throw new Error('X, Y and Z of the reference point must be numbers');
      await api.putReference(state.sessionId!, { value: v as [number, number, number], units: ev.unit, point_name: 'reference point' });
      await refresh();
      setRefSaved(true);
    } catch (e) {
      setRefError(messageOf(e));
    }
  };
  return (
    <div>
      <Card title="Reference point (TCS)" testid="reference-card">
        <p className="hint">A mark measured by the tracker and visible to the robot camera from the evaluation poses.</p>
        <div className="row">
          <LengthUnitSelect label="Unit" value={ev.unit} allowEmpty testid="reference-unit" disabled={ro} onChange={(u) => dispatch({ type: 'setReference', value: ev.reference, unit: u })} onConvert={(from, to) => dispatch({ type: 'convertUnit', target: 'reference', from, to })} />
        </div>
        <Vec3Field label="Reference point in TCS" value={ev.reference} testid="reference" disabled={ro} onChange={(v) => dispatch({ type: 'setReference', value: v })} />
        {!ro && (
          <div className="row">
            <button type="button" className="btn primary" data-testid="save-reference" disabled={!tryVec3(ev.reference, ev.unit)} onClick={saveRef}>Save reference point</button>
            {serverRef && <Badge kind="ok" testid="reference-stored">stored: {serverRef.map((x) => fmt(x, 2)).join(', ')} mm</Badge>}
          </div>
        )}
        {refError && <Msg kind="error" testid="reference-error">{refError}</Msg>}
        {refSaved && <Msg kind="ok">Reference point saved.</Msg>}
      </Card>

      {unitSlip && (
        <Msg kind="warn" testid="reference-predicted-warning">
          With the current calibration the reference point falls outside every shot's image (or behind the camera). Check the
          reference point's unit and value{ev.unit === 'mm' ? ' (values in metres typed as mm?)' : ''} and the shots' robot poses.
        </Msg>
      )}
      {ev.shots.map((s, i) => <ShotCard key={s.id} shot={s} index={i} />)}
      {!ro && <button type="button" className="btn" data-testid="add-shot" onClick={() => dispatch({ type: 'addShot' })}>+ Add an evaluation shot</button>}
      {!ro && ev.shots.length > 0 && <PixelImport />}

      <Card title="Evaluate" testid="evaluate-card">
        <MissingList items={status.missing} testid="evaluation-missing" />
        {unsentShots.length > 0 && <Msg kind="warn">{unsentShots.length} shot(s) not added to the session yet.</Msg>}
        <RunPanel label="Run with the evaluation" disabled={!status.done || !serverRef || unsentShots.length > 0 || !(detail?.evaluation?.shots.length)} testid="eval-run" />
        <ChecksList checks={checksOfStep(state.result, 4)} testid="evaluation-checks" title="Checks of the evaluation" />
        <div style={{ marginTop: '0.75rem' }}>
          <EvaluationTable result={state.result} testid="eval-table" />
        </div>
      </Card>
    </div>
  );
}

function ShotCard(props: { shot: ShotDraft; index: number }) {
  const { state, dispatch, refresh, onStale } = useWizard();
  const s = props.shot;
  const onServer = !!s.itemId || !!s.image?.itemId || s.id.startsWith('srv-');
  const [editing, setEditing] = useState(false);
  const ro = state.readOnly || (onServer && !editing);
  const ref = { index: s.itemIndex ?? s.image?.itemIndex ?? props.index, id: s.itemId ?? s.image?.itemId ?? s.id.replace('srv-shot-', '') };
  const name = `shot ${props.index + 1}${s.image ? ` (${s.image.fileName})` : ''}`;
  const predicted = predictedPixel(state, s);
  const { busy, error, act } = useAction(null);
  const camera = robotCameraKey(state);
  const cam = state.setup.cameras.find((c) => c.key === camera);
  const set = (patch: Partial<ShotDraft>) => dispatch({ type: 'setShot', id: s.id, patch });
  const add = act(async () => {
    const pose = robotPose(s.pose, `evaluation.shots[${props.index}].robot_pose`);
    if (!s.point) throw new Error('tap the reference point in the image');
    const taken = state.evaluation.shots.some((x) => x.id !== s.id && x.image?.fileName === s.image?.fileName);
    const out = await api.addShot(state.sessionId!, {
      point_px: s.point, robot_pose: poseIn(pose), image_id: s.image ? Number(s.image.imageId) : null, camera,
      filename: s.image ? (taken ? `eval/${String(props.index + 1).padStart(2, '0')}-${s.image.fileName}` : `eval/${s.image.fileName}`) : null,
    });
    set({ image: s.image ? { ...s.image, itemId: String(out.id), itemIndex: out.index } : null, itemId: String(out.id), itemIndex: out.index });
    await refresh();
  });
  const remove = act(async () => {
    try {
      if (onServer) await api.deleteShot(state.sessionId!, ref);
    } catch (e) {
      if (await onStale(e, `remove ${name}`)) return;
      throw e;
    }
    dispatch({ type: 'removeShot', id: s.id });
    await refresh();
  });
  const saveEdit = act(async () => {
    const pose = robotPose(s.pose, `evaluation.shots[${props.index}].robot_pose`);
    if (!s.point) throw new Error('give the reference point pixel');
    try {
      await api.patchShot(state.sessionId!, ref, { point_px: s.point, robot_pose: poseIn(pose) });
    } catch (e) {
      if (await onStale(e, `save ${name}`)) {
        setEditing(false);
        return;
      }
      throw e;
    }
    setEditing(false);
    await refresh();
  });
  // Typed coordinates: the point is set once both parse (a half-typed pair sets nothing).
  const [typed, setTyped] = useState<[string, string]>(['', '']);
  const setCoord = (i: 0 | 1, text: string) => {
    const next: [string, string] = [...typed] as [string, string];
    next[i] = text;
    const cur = s.point;
    for (const k of [0, 1] as const) if (k !== i && next[k] === '' && cur) next[k] = String(cur[k]);
    setTyped(next);
    const u = parseNumber(next[0]);
    const v = parseNumber(next[1]);
    if (u !== null && v !== null) set({ point: [u, v] });
  };
  return (
    <Card
      title={`Evaluation shot ${props.index + 1}`}
      testid={`shot-${props.index}`}
      actions={
        <>
          {onServer && !editing && <span className="badge ok" data-testid={`shot-${props.index}-stored`}>stored</span>}
          {onServer && editing && <span className="badge warn" data-testid={`shot-${props.index}-edited`}>edited here, not stored</span>}
          {!onServer && <span className="badge none">not stored yet</span>}
          {!state.readOnly && onServer && !editing && <button type="button" className="btn small" data-testid={`shot-${props.index}-edit`} onClick={() => setEditing(true)}>Edit</button>}
          {!state.readOnly && <button type="button" className="btn small danger" data-testid={`shot-${props.index}-remove`} disabled={busy} onClick={remove}>Remove</button>}
        </>
      }
    >
      {!ro && !onServer && (
        <FileButton
          label={s.image ? 'Replace image' : 'Choose shot image'}
          accept={IMAGE_ACCEPT}
          testid={`shot-${props.index}-file`}
          primary={!s.image}
          disabled={busy}
          onFiles={([f]) => act(async () => {
            const img = await api.uploadImage(f);
            set({ image: { imageId: String(img.id), fileName: f.name, width: img.width, height: img.height }, point: null });
          })()}
        />
      )}
      {s.image && (
        <div style={{ marginTop: '0.5rem' }}>
          <PointPicker
            imageId={s.image.imageId}
            width={s.image.width ?? Number(cam?.width ?? 1600)}
            height={s.image.height ?? Number(cam?.height ?? 1200)}
            value={s.point}
            disabled={ro}
            label={`Reference point in shot ${props.index + 1}`}
            testid={`shot-${props.index}-picker`}
            predicted={predicted}
            onChange={(p) => set({ point: p })}
          />
        </div>
      )}
      <div className="row" data-testid={`shot-${props.index}-typed`}>
        <PixelField label="Point x [px]" value={s.point?.[0]} disabled={ro} testid={`shot-${props.index}-u`} onChange={(t) => setCoord(0, t)} />
        <PixelField label="Point y [px]" value={s.point?.[1]} disabled={ro} testid={`shot-${props.index}-v`} onChange={(t) => setCoord(1, t)} />
      </div>
      <PoseFields value={s.pose} disabled={ro} testid={`shot-${props.index}-pose`} onChange={(p) => set({ pose: p })} />
      {error && <Msg kind="error" testid={`shot-${props.index}-error`}>{error}</Msg>}
      {!ro && !onServer && (
        <button type="button" className="btn primary" data-testid={`shot-${props.index}-add`} disabled={busy || !s.point} onClick={add}>
          {busy ? 'Sending…' : 'Add shot to the session'}
        </button>
      )}
      {onServer && editing && (
        <div className="row">
          <button type="button" className="btn primary" data-testid={`shot-${props.index}-save`} disabled={busy || !s.point} onClick={saveEdit}>{busy ? 'Saving…' : 'Save the shot'}</button>
          <button type="button" className="btn" onClick={() => { setEditing(false); void refresh(); }}>Cancel</button>
        </div>
      )}
    </Card>
  );
}


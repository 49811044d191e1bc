/** Step 3: robot-camera images of the observed plate with the robot pose of each; then the run,
 * with a progress bar from the job's event stream, and H_ccs_rcs as soon as the job ends. */
import { useEffect, useState } from 'react';
import type { ImageDetections } from '../api/service';
import { api } from '../api/service';
import { DetectionPreview, PlateLegend } from '../components/images';
import { PoseFields } from '../components/PoseFields';
import { PoseView } from '../components/PoseView';
import { RunPanel } from '../components/RunPanel';
import { HeadingCard } from '../components/HeadingCard';
import { Card, FileButton, Msg, MissingList } from '../components/ui';
import { ChecksList, RevisionAction, asksForRevision } from '../components/truth';
import { checksOfField, checksOfStep } from '../state/truth';
import { fmt } from '../lib/units';
import { useWizard } from '../state/context';
import { robotPose, stepStatus } from '../state/convert';
import { judgeDetections } from '../state/hydrate';
import { observedPlate, robotCameraKey, type CaptureDraft } from '../state/wizard';
import { IMAGE_ACCEPT } from './ChainStep';
import type { Mat4 } from '../lib/pose';
import { useAction } from '../components/useAction';
import { NextBestView } from '../components/NextBestView';

export function poseIn(p: ReturnType<typeof robotPose>) {
  if ('H_tcs_rcs' in p) {
    return { H_tcs_rcs: p.H_tcs_rcs as [[number, number, number, number], [number, number, number, number], [number, number, number, number], [number, number, number, number]], units: 'mm' as const };
  }
  if ('imu_yaw_deg' in p) return { reflector_tcs: p.reflector_tcs, imu_yaw_deg: p.imu_yaw_deg, units: 'mm' as const };
  return { reflector_tcs: p.reflector_tcs, yaw_deg: p.yaw_deg, units: 'mm' as const };
}

export function CaptureStep() {
  const { state, dispatch } = useWizard();
  const ro = state.readOnly;
  const plate = observedPlate(state);
  const camera = robotCameraKey(state);
  const status = stepStatus(state, 3);
  const pending = status.missing.filter((m) => m !== 'run the calibration');
  const result = state.result as { H_ccs_rcs?: Mat4; captures?: { index: number; rms_px?: number; corners?: number }[]; warnings?: string[] } | null;
  return (
    <div>
      <p className="hint">The robot camera photographs the observed plate {plate}; for each image give the robot pose: the tracker reading of the robot's reflector and the heading, or the whole H_tcs_rcs.</p>
      {state.captures.map((c, i) => <CaptureCard key={c.id} capture={c} index={i} />)}
      {!ro && (
        <button type="button" className="btn" data-testid="add-capture" onClick={() => dispatch({ type: 'addCapture', plate, camera })}>
          + Add a capture
        </button>
      )}
      <HeadingCard />
      <NextBestView prefer="capture" />
      <Card title="Calibrate" testid="calibrate-card">
        <MissingList items={pending} testid="capture-missing" />
        <RunPanel disabled={pending.length > 0} testid="run" />
        {result?.H_ccs_rcs && (
          <div style={{ marginTop: '0.75rem' }}>
            <h3>Result H_ccs_rcs</h3>
            <PoseView H={result.H_ccs_rcs} testid="capture-result" />
            <ChecksList checks={checksOfStep(state.result, 3)} testid="capture-checks" title="Checks of the captures" />
            {(result.warnings ?? []).map((w, i) => <Msg key={i} kind="warn">{w}</Msg>)}
          </div>
        )}
      </Card>
    </div>
  );
}

function CaptureCard(props: { capture: CaptureDraft; index: number }) {
  const { state, dispatch, refresh, detail, onStale } = useWizard();
  const c = props.capture;
  const onServer = !!c.image?.itemId;
  const [editing, setEditing] = useState(false);
  const ro = state.readOnly || (onServer && !editing);
  const checks = checksOfField(state.result, `captures[${props.index}]`);
  const { busy, error, act } = useAction(c.error ?? null);
  const serverCap = onServer ? detail?.captures.find((x) => String(x.id) === c.image!.itemId) : undefined;
  const [fetched, setFetched] = useState<ImageDetections | null>(null);
  useEffect(() => {
    // Captures imported from a bundle carry no detection yet: ask the service once.
    if (serverCap && !serverCap.detection && !fetched && state.sessionId) {
      api.detections(serverCap.image_id, state.sessionId, serverCap.camera).then(setFetched).catch(() => undefined);
    }
  }, [serverCap, fetched, state.sessionId]);
  const det = serverCap?.detection ?? fetched;
  const judged = det ? judgeDetections(det, [c.plate, c.plate]) : null;
  const found = judged?.found.filter((f) => f.plate === c.plate) ?? [];
  const cam = state.setup.cameras.find((x) => x.key === c.camera);
  let poseProblem: string | null = null;
  try {
    robotPose(c.pose, 'pose');
  } catch (e) {
    poseProblem = (e as Error).message;
  }

  const add = act(async () => {
    const pose = robotPose(c.pose, `captures[${props.index}].robot_pose`);
    const taken = state.captures.some((x) => x.id !== c.id && x.image?.itemId && x.image.fileName === c.image!.fileName);
    const out = await api.addCapture(state.sessionId!, {
      image_id: Number(c.image!.imageId), camera: c.camera, plate: c.plate, robot_pose: poseIn(pose),
      filename: taken ? `robot/${String(props.index + 1).padStart(2, '0')}-${c.image!.fileName}` : `robot/${c.image!.fileName}`,
    });
    dispatch({ type: 'setCapture', id: c.id, patch: { image: { ...c.image!, itemId: String(out.id), itemIndex: out.index } } });
    await refresh();
  });

  const ref = () => ({ index: c.image!.itemIndex ?? props.index, id: c.image!.itemId! });
  const name = `capture ${props.index + 1} (${c.image?.fileName ?? 'no image'})`;
  const remove = act(async () => {
    try {
      if (onServer) await api.deleteCapture(state.sessionId!, ref());
    } catch (e) {
      if (await onStale(e, `remove ${name}`)) return;
      throw e;
    }
    dispatch({ type: 'removeCapture', id: c.id });
    await refresh();
  });
  const savePose = act(async () => {
    const pose = robotPose(c.pose, `captures[${props.index}].robot_pose`);
    try {
      await api.patchCapture(state.sessionId!, ref(), { robot_pose: poseIn(pose) });
    } catch (e) {
      if (await onStale(e, `save the pose of ${name}`)) {
        setEditing(false);
        return;
      }
      throw e;
    }
    setEditing(false);
    await refresh();
  });

  return (
    <Card
      title={`Capture ${props.index + 1}`}
      testid={`capture-${props.index}`}
      actions={
        <>
          {onServer && !editing && <span className="badge ok" data-testid={`capture-${props.index}-stored`}>stored</span>}
          {onServer && editing && <span className="badge warn" data-testid={`capture-${props.index}-edited`}>edited here, not stored</span>}
          {!onServer && <span className="badge none" data-testid={`capture-${props.index}-local`}>not stored yet</span>}
          {!state.readOnly && onServer && !editing && (
            <button type="button" className="btn small" data-testid={`capture-${props.index}-edit`} disabled={busy} onClick={() => setEditing(true)}>Edit pose</button>
          )}
          {!state.readOnly && (
            <button type="button" className="btn small danger" data-testid={`capture-${props.index}-remove`} disabled={busy} onClick={remove}>Remove</button>
          )}
        </>
      }
    >
      <ChecksList checks={checks} testid={`capture-${props.index}-checks`} />
      <div className="grid two">
        <div>
          {!state.readOnly && !onServer && (
            <FileButton
              label={c.image ? 'Replace image' : 'Choose robot image'}
              accept={IMAGE_ACCEPT}
              testid={`capture-${props.index}-file`}
              primary={!c.image}
              disabled={busy}
              onFiles={([f]) => act(async () => {
                const img = await api.uploadImage(f);
                dispatch({ type: 'setCapture', id: c.id, patch: { image: { imageId: String(img.id), fileName: f.name, width: img.width, height: img.height } } });
              })()}
            />
          )}
          {c.image && (
            <>
              {found.length > 0 && <PlateLegend found={found} expected={[c.plate]} order={state.setup.chainOrder} testid={`capture-${props.index}-legend`} />}
              {judged && !found.length && <Msg kind="error">{c.plate} was not found in this image: retake it with the whole plate in view.</Msg>}
              <DetectionPreview
                imageId={c.image.imageId}
                width={c.image.width ?? Number(cam?.width ?? 1600)}
                height={c.image.height ?? Number(cam?.height ?? 1200)}
                found={found}
                order={state.setup.chainOrder}
                testid={`capture-${props.index}-preview`}
                alt={`Robot image ${c.image.fileName}`}
              />
              <p className="hint">{c.image.fileName}{found[0] ? ` — ${found[0].corners} corners, RMS ${fmt(found[0].rms_px, 3)} px` : ''}</p>
            </>
          )}
        </div>
        <div>
          <PoseFields value={c.pose} disabled={ro} testid={`capture-${props.index}-pose`} onChange={(p) => dispatch({ type: 'setCapture', id: c.id, patch: { pose: p } })} />
          {!ro && c.pose && poseProblem && (c.pose.kind === 'matrix' ? c.pose.matrix : c.pose.yaw) && <p className="hint" style={{ color: 'var(--bad)' }}>{poseProblem}</p>}
          {error && <Msg kind="error" testid={`capture-${props.index}-error`}>{error}</Msg>}
          {error && asksForRevision(error) && state.sessionId && <RevisionAction sessionId={state.sessionId} step={3} />}
          {!ro && !onServer && (
            <button type="button" className="btn primary" data-testid={`capture-${props.index}-add`} disabled={busy || !c.image || !!poseProblem} onClick={add}>
              {busy ? 'Sending…' : 'Add to the session'}
            </button>
          )}
          {onServer && editing && (
            <div className="row">
              <button type="button" className="btn primary" data-testid={`capture-${props.index}-save-pose`} disabled={busy || !!poseProblem} onClick={savePose}>
                {busy ? 'Saving…' : 'Save the pose'}
              </button>
              <button type="button" className="btn" data-testid={`capture-${props.index}-cancel-edit`} disabled={busy} onClick={() => { setEditing(false); void refresh(); }}>Cancel</button>
            </div>
          )}
        </div>
      </div>
    </Card>
  );
}

/** Step 0: robot (reflector lever arm), cameras (typed, imported YAML, or calibrated here from
 * images of a plate), plates with id ranges and a printable board of each, or an earlier
 * calibration object reused. Creating the session sends all of it at once. */
import { useEffect, useState } from 'react';
import { messageOf } from '../api/client';
import { api, type CameraOut, type ObjectSummary, type RobotOut } from '../api/service';
import { BoardPrint } from '../components/BoardPrint';
import { CameraCalibration, type PlateOption } from '../components/CameraCalibration';
import { Card, FileButton, LengthUnitSelect, Msg, MissingList, TextField, Vec3Field } from '../components/ui';
import { parseCameraYaml, CameraImportError } from '../lib/camerayaml';
import { DICTIONARY_SIZES, idRange, markerCount, nextFirstId, plateColour } from '../lib/plates';
import { fmt, parseNumber } from '../lib/units';
import { navigate } from '../route';
import { useWizard } from '../state/context';
import { adoptNewDraft } from '../state/draft';
import { cameraDraft } from '../state/hydrate';
import { cameraSpec, plateSpec, setupProblems, vec3 } from '../state/convert';
import { DEFAULT_PLATE, type CameraDraft, type PlateDraft } from '../state/wizard';

export function SetupStep() {
  const { state, dispatch, detail, refresh, onStale } = useWizard();
  const created = !!state.sessionId;
  const locked = created || state.readOnly;
  // A session that is not finalised: a wrong lever arm or camera can be corrected (the latest
  // result then is of other inputs and says so); the plates belong to the calibration object.
  const fixable = created && !state.readOnly;
  const [fixMsg, setFixMsg] = useState<{ kind: 'ok' | 'error'; text: string; what: string } | null>(null);
  const [fixing, setFixing] = useState(false);
  const fix = async (what: string, f: () => Promise<unknown>) => {
    setFixMsg(null);
    setFixing(true);
    try {
      await f();
      await refresh();
      setFixMsg({ kind: 'ok', what, text: `Stored: ${what}.${detail?.latest_result_id ? ' The latest result was computed with the old value: run the calibration again.' : ''}` });
    } catch (e) {
      if (await onStale(e, `store ${what}`)) return;
      setFixMsg({ kind: 'error', what, text: messageOf(e) });
    } finally {
      setFixing(false);
    }
  };
  const serverCam = (key: string) => detail?.cameras?.[key]?.spec ?? null;
  const leverArmChanged = fixable && detail ? (() => {
    try {
      const v = vec3(state.setup.reflectorRcs, state.setup.reflectorUnit, 'robot.reflector_rcs');
      return v.some((x, i) => Math.abs(x - detail.robot_detail.reflector_rcs[i]) > 1e-9);
    } catch {
      return false;
    }
  })() : false;
  const [robots, setRobots] = useState<RobotOut[]>([]);
  const [cameras, setCameras] = useState<CameraOut[]>([]);
  const [objects, setObjects] = useState<ObjectSummary[]>([]);
  const [objectId, setObjectId] = useState<string>('');
  const [error, setError] = useState<string | null>(null);
  const [busy, setBusy] = useState(false);

  useEffect(() => {
    if (state.readOnly) return;
    api.listRobots().then(setRobots).catch(() => setRobots([]));
    api.listCameras().then(setCameras).catch(() => setCameras([]));
    api.listObjects().then(setObjects).catch(() => setObjects([]));
  }, [state.readOnly]);

  const object = objects.find((o) => String(o.id) === objectId) ?? null;
  const problems = [
    ...setupProblems(state).filter((p) => !(objectId && p.field.startsWith('plates'))),
    ...(object ? objectCameraProblems(state.setup.cameras, object) : []),
  ];
  /** Reusing an object: its cameras (the chain camera) are the session's cameras of those names. */
  const chooseObject = (id: string) => {
    setObjectId(id);
    const o = objects.find((x) => String(x.id) === id);
    for (const [key, cam] of Object.entries(o?.cameras ?? {})) {
      const c = state.setup.cameras.find((x) => x.key === key);
      if (!c) continue;
      dispatch({ type: 'setCamera', key, patch: { ...cameraDraft(key, cam.spec, `calibration object ${o!.id}: ${cam.source ?? cam.name}`, cam.id), role: c.role } });
    }
  };
  const plateOptions: PlateOption[] = state.setup.chainOrder.map((n) => state.setup.plates.find((p) => p.name === n)).filter((p): p is PlateDraft => !!p).map((p) => ({ name: p.name, spec: specOrNull(p) }));

  const create = async () => {
    setError(null);
    setBusy(true);
    try {
      const s = state.setup;
      const body: Parameters<typeof api.createSession>[0] = {
        name: state.name || null,
        cameras: Object.fromEntries(s.cameras.map((c) => [c.key, cameraSpec(c)])),
      };
      if (s.robotId) body.robot_id = Number(s.robotId);
      else body.robot = { name: s.robotName, reflector_rcs: vec3(s.reflectorRcs, s.reflectorUnit, 'robot.reflector_rcs'), units: 'mm' };
      if (objectId) body.object_id = Number(objectId);
      else {
        body.plates = Object.fromEntries(s.chainOrder.map((n) => [n, plateSpec(s.plates.find((p) => p.name === n)!)]));
        body.reference_plate = s.chainOrder[0];
      }
      const d = await api.createSession(body);
      const id = String(d.id);
      dispatch({ type: 'setSession', sessionId: id });
      adoptNewDraft(id);
      // The "new" form leaves the history: Back from step 1 returns to this session's set-up,
      // not to an empty form that would invite a duplicate session.
      navigate({ page: 'session', id, step: 0, view: false }, true);
      navigate({ page: 'session', id, step: 1, view: false });
    } catch (e) {
      setError(messageOf(e));
    } finally {
      setBusy(false);
    }
  };

  return (
    <div>
      {fixable && (
        <Msg kind="info" testid="setup-locked">
          The session exists: its plates belong to its calibration object and are fixed. A wrong lever arm or camera can be corrected here and stored; a result computed before then says it is out of date, and the calibration runs again.
        </Msg>
      )}
      {created && state.readOnly && (
        <Msg kind="info" testid="setup-locked">
          The session is finalised (or shown read-only): its set-up is fixed. A new revision on the Result page makes an editable copy.
        </Msg>
      )}
      <Card title="Session">
        <TextField label="Session name (optional)" value={state.name} testid="session-name" disabled={locked} onChange={(v) => dispatch({ type: 'setName', name: v })} />
      </Card>

      <Card title="Robot" testid="robot-card">
        {!locked && robots.length > 0 && (
          <label className="field">
            <span className="lbl">Robot</span>
            <select
              data-testid="robot-select"
              value={state.setup.robotId ?? ''}
              onChange={(e) => {
                const r = robots.find((x) => String(x.id) === e.target.value);
                if (!r) dispatch({ type: 'setRobot', robotId: null });
                else dispatch({ type: 'setRobot', robotId: String(r.id), name: r.name ?? `robot ${r.id}`, reflector: r.reflector_rcs.map(String) as [string, string, string], unit: 'mm' });
              }}
            >
              <option value="">A new robot</option>
              {robots.map((r) => <option key={r.id} value={r.id}>{r.name ?? `robot ${r.id}`} (reflector {r.reflector_rcs.map((v) => fmt(v, 1)).join(', ')} mm)</option>)}
            </select>
          </label>
        )}
        <div className="grid">
          <TextField label="Robot name" value={state.setup.robotName} testid="robot-name" disabled={locked || !!state.setup.robotId} onChange={(v) => dispatch({ type: 'setRobot', name: v })} />
          <LengthUnitSelect label="Unit of the lever arm" value={state.setup.reflectorUnit} testid="robot-unit" disabled={!fixable && (locked || !!state.setup.robotId)} onChange={(u) => dispatch({ type: 'setRobot', unit: u })} onConvert={(from, to) => dispatch({ type: 'convertUnit', target: 'robot', from, to })} />
        </div>
        <Vec3Field label="Reflector centre in RCS (lever arm)" value={state.setup.reflectorRcs} testid="robot-reflector" disabled={!fixable && (locked || !!state.setup.robotId)} onChange={(v) => dispatch({ type: 'setRobot', reflector: v })} />
        {fixable && (
          <div className="row" style={{ marginTop: '0.4rem' }}>
            <button
              type="button"
              className="btn primary"
              data-testid="save-lever-arm"
              disabled={fixing || !leverArmChanged}
              onClick={() => void fix('the lever arm', async () => {
                const r = await api.createRobot({ name: detail?.robot_detail.name ?? null, reflector_rcs: vec3(state.setup.reflectorRcs, state.setup.reflectorUnit, 'robot.reflector_rcs'), units: 'mm' });
                await api.patchSession(state.sessionId!, { robot_id: r.id });
              })}
            >
              Store the corrected lever arm
            </button>
            {!leverArmChanged && <span className="hint">Change a value to correct it.</span>}
          </div>
        )}
        {fixMsg?.what === 'the lever arm' && <Msg kind={fixMsg.kind} testid="lever-arm-msg">{fixMsg.text}</Msg>}
      </Card>

      <Card title="Cameras" testid="cameras-card">
        <p className="hint">OpenCV model: pinhole K and 0, 4, 5, 8, 12 or 14 distortion coefficients. Import an OpenCV FileStorage YAML, a ROS camera_info YAML or HALCON camera parameters (converted by the service), reuse a stored camera, calibrate the camera here from images of a plate, or type the values.</p>
        <div className="grid two">
          {state.setup.cameras.map((c) => (
            <div key={c.key}>
              <CameraForm camera={c} stored={cameras} locked={locked && !fixable} onChange={(patch) => dispatch({ type: 'setCamera', key: c.key, patch })} />
              {fixable && (
                <CameraSave camera={c} stored={serverCam(c.key)} busy={fixing} onSave={(spec) => void fix(`camera “${c.key}”`, () => api.putCamera(state.sessionId!, c.key, spec))} />
              )}
              {fixMsg?.what === `camera “${c.key}”` && <Msg kind={fixMsg.kind} testid={`camera-${c.key}-save-msg`}>{fixMsg.text}</Msg>}
            </div>
          ))}
        </div>
        {!locked && (
          <CameraCalibration
            cameras={state.setup.cameras.map((c) => ({ key: c.key, title: cameraTitle(c) }))}
            plates={plateOptions}
            onUse={(key, cam, source, stored) => {
              const c = state.setup.cameras.find((x) => x.key === key);
              dispatch({ type: 'setCamera', key, patch: { ...cameraDraft(key, cam, source, stored?.id), role: c?.role ?? 'other' } });
              if (stored) setCameras((l) => (l.some((x) => x.id === stored.id) ? l : [...l, stored]));
            }}
          />
        )}
      </Card>

      <Card title="Plates" testid="plates-card">
        {!locked && objects.length > 0 && (
          <label className="field" style={{ marginBottom: '0.6rem' }}>
            <span className="lbl">Calibration object</span>
            <select data-testid="object-select" value={objectId} onChange={(e) => chooseObject(e.target.value)}>
              <option value="">New plates (a new calibration object)</option>
              {objects.map((o) => (
                <option key={o.id} value={o.id}>
                  Object {o.id}{o.name ? ` “${o.name}”` : ''}: {o.plates.join(', ')}, {o.n_chain} chain images{o.frozen ? ' (finalised, reused read-only)' : ''}
                </option>
              ))}
            </select>
          </label>
        )}
        {objectId ? (
          <Msg kind="info" testid="object-reused">
            The plates, chain images, nests and tracker readings of object {objectId} are reused
            {Object.keys(object?.cameras ?? {}).length > 0 && <>, and its camera{Object.keys(object!.cameras!).length > 1 ? 's' : ''} {Object.keys(object!.cameras!).map((k) => `“${k}”`).join(', ')} (the chain images were taken with it)</>}.
          </Msg>
        ) : (
          <PlatesEditor locked={locked} />
        )}
      </Card>

      {!created && (
        <Card title="Create the session">
          <MissingList items={problems.map((p) => p.message)} testid="setup-missing" />
          {error && <Msg kind="error" testid="setup-error">{error}</Msg>}
          <div className="row" style={{ marginTop: '0.5rem' }}>
            <button type="button" className="btn primary" data-testid="create-session" disabled={busy || problems.length > 0} onClick={create}>
              {busy ? 'Creating…' : 'Create session and continue'}
            </button>
          </div>
        </Card>
      )}
    </div>
  );
}

/** A session camera named like one of the reused object's cameras must be that camera (model,
 * size, K and dist; the source does not matter): the service would otherwise refuse the run. */
export function objectCameraProblems(cameras: CameraDraft[], object: ObjectSummary): { field: string; message: string }[] {
  const out: { field: string; message: string }[] = [];
  for (const c of cameras) {
    const o = object.cameras?.[c.key];
    if (!o) continue;
    let spec;
    try {
      spec = cameraSpec(c);
    } catch {
      continue; // the camera's own problem is listed already
    }
    const trim = (d: number[]) => { const x = [...d]; while (x.length && x[x.length - 1] === 0) x.pop(); return x; };
    const same = spec.width === o.spec.width && spec.height === o.spec.height
      && JSON.stringify(spec.K) === JSON.stringify(o.spec.K.map((r) => r.map(Number)))
      && JSON.stringify(trim(spec.dist ?? [])) === JSON.stringify(trim((o.spec.dist ?? []).map(Number)));
    if (!same) {
      out.push({ field: `cameras.${c.key}`, message: `camera “${c.key}” differs from the camera “${c.key}” of calibration object ${object.id} (its chain images were taken with that one): choose the object again to take its camera` });
    }
  }
  return out;
}

/** Store a corrected camera of a created session (on when the form differs from what is stored). */
function CameraSave(props: { camera: CameraDraft; stored: CameraOut['spec'] | null; busy: boolean; onSave: (spec: ReturnType<typeof cameraSpec>) => void }) {
  let spec: ReturnType<typeof cameraSpec> | null = null;
  try {
    spec = cameraSpec(props.camera);
  } catch {
    spec = null;
  }
  const s = props.stored;
  const trim = (d: number[]) => { const x = [...d]; while (x.length && x[x.length - 1] === 0) x.pop(); return x; };
  const changed = !!spec && (!s || spec.width !== s.width || spec.height !== s.height || JSON.stringify(spec.K) !== JSON.stringify(s.K)
    || JSON.stringify(trim(spec.dist ?? [])) !== JSON.stringify(trim((s.dist ?? []).map(Number))));
  return (
    <div className="row" style={{ margin: '0.3rem 0 0.8rem' }}>
      <button type="button" className="btn primary" data-testid={`camera-${props.camera.key}-save`} disabled={props.busy || !changed || !spec} onClick={() => spec && props.onSave(spec)}>
        Store the corrected camera “{props.camera.key}”
      </button>
    </div>
  );
}

function specOrNull(p: PlateDraft) {
  try {
    return plateSpec(p);
  } catch {
    return null;
  }
}

function cameraTitle(c: CameraDraft): string {
  return c.role === 'aux' ? 'Auxiliary camera (chain images)' : c.role === 'robot' ? 'Robot camera' : `Camera ${c.key}`;
}

function CameraForm(props: { camera: CameraDraft; stored: CameraOut[]; locked: boolean; onChange: (p: Partial<CameraDraft>) => void }) {
  const c = props.camera;
  const [msg, setMsg] = useState<{ kind: 'ok' | 'error'; text: string } | null>(null);
  let problem: string | null = null;
  try {
    cameraSpec(c);
  } catch (e) {
    problem = (e as Error).message;
  }
  const title = cameraTitle(c);
  return (
    <fieldset className="fieldset" data-testid={`camera-${c.key}`} disabled={props.locked}>
      <legend>{title} — “{c.key}”</legend>
      <div className="row" style={{ marginBottom: '0.4rem' }}>
        <FileButton
          label="Import camera file"
          accept=".yml,.yaml,.dat,.cal,.txt,.json,text/yaml,application/x-yaml"
          testid={`camera-${c.key}-import`}
          disabled={props.locked}
          onFiles={async ([f]) => {
            const fill = (cam: { width: number; height: number; K: number[][]; dist: number[] }, source: string) => props.onChange({
              width: String(cam.width), height: String(cam.height), fx: String(cam.K[0][0]), fy: String(cam.K[1][1]),
              cx: String(cam.K[0][2]), cy: String(cam.K[1][2]), dist: cam.dist.join(', '), source,
            });
            const isYaml = /\.(ya?ml)$/i.test(f.name);
            try {
              if (!isYaml) throw new CameraImportError('not YAML');
              // OpenCV FileStorage / ROS camera_info YAML: read here, no round trip.
              const cam = parseCameraYaml(await f.text(), f.name);
              fill(cam, cam.source);
              setMsg({ kind: 'ok', text: `Imported ${cam.source}: ${cam.width}×${cam.height} px, ${cam.dist.length} coefficients.` });
            } catch (e) {
              if (isYaml) {
                setMsg({ kind: 'error', text: e instanceof CameraImportError ? e.message : `${f.name}: ${(e as Error).message}` });
                return;
              }
              // Other formats (HALCON camera parameters ...): the service converts them.
              try {
                const r = await api.importCamera(f);
                const cam = r.camera as { width: number; height: number; K: number[][]; dist: number[]; source?: string };
                fill(cam, cam.source ?? `${r.source_format}: ${f.name}`);
                setMsg({ kind: 'ok', text: `Imported ${r.source_format} (${f.name}): ${cam.width}×${cam.height} px, ${cam.dist.length} coefficients; conversion residual RMS ${fmt(r.residual_rms_px, 3)} px, max ${fmt(r.residual_max_px, 3)} px.${r.notes.length ? ' ' + r.notes.join(' ') : ''}` });
              } catch (e2) {
                setMsg({ kind: 'error', text: messageOf(e2) });
              }
            }
          }}
        />
        {props.stored.length > 0 && (
          <select
            aria-label={`Reuse a stored camera for ${c.key}`}
            data-testid={`camera-${c.key}-stored`}
            value=""
            style={{ width: 'auto', flex: '1 1 12rem' }}
            onChange={(e) => {
              const s = props.stored.find((x) => String(x.id) === e.target.value);
              if (s) {
                const d = cameraDraft(c.key, s.spec, s.source ?? `stored camera ${s.name}`, s.id);
                props.onChange({ ...d, role: c.role });
              }
            }}
          >
            <option value="">Reuse a stored camera…</option>
            {props.stored.map((s) => <option key={s.id} value={s.id}>{s.name} ({s.spec.width}×{s.spec.height})</option>)}
          </select>
        )}
      </div>
      {msg && <Msg kind={msg.kind} testid={`camera-${c.key}-msg`}>{msg.text}</Msg>}
      <div className="grid" style={{ gridTemplateColumns: 'repeat(auto-fit, minmax(min(100%, 110px), 1fr))' }}>
        <TextField label="Width [px]" numeric value={c.width} testid={`camera-${c.key}-width`} onChange={(v) => props.onChange({ width: v, source: 'entered by hand' })} />
        <TextField label="Height [px]" numeric value={c.height} testid={`camera-${c.key}-height`} onChange={(v) => props.onChange({ height: v, source: 'entered by hand' })} />
        <TextField label="fx [px]" numeric value={c.fx} testid={`camera-${c.key}-fx`} onChange={(v) => props.onChange({ fx: v, source: 'entered by hand' })} />
        <TextField label="fy [px]" numeric value={c.fy} testid={`camera-${c.key}-fy`} onChange={(v) => props.onChange({ fy: v, source: 'entered by hand' })} />
        <TextField label="cx [px]" numeric value={c.cx} testid={`camera-${c.key}-cx`} onChange={(v) => props.onChange({ cx: v, source: 'entered by hand' })} />
        <TextField label="cy [px]" numeric value={c.cy} testid={`camera-${c.key}-cy`} onChange={(v) => props.onChange({ cy: v, source: 'entered by hand' })} />
      </div>
      <TextField label="Distortion k1, k2, p1, p2[, k3 …]" value={c.dist} testid={`camera-${c.key}-dist`} onChange={(v) => props.onChange({ dist: v, source: 'entered by hand' })} />
      <p className="hint" data-testid={`camera-${c.key}-source`}>Source: {c.source}</p>
      {problem && (c.width || c.fx) && <p className="hint" style={{ color: 'var(--bad)' }}>{problem}</p>}
    </fieldset>
  );
}

function PlatesEditor(props: { locked: boolean }) {
  const { state, dispatch } = useWizard();
  const order = state.setup.chainOrder;
  const plates = order.map((n) => state.setup.plates.find((p) => p.name === n)!).filter(Boolean);
  const geo = Object.fromEntries(plates.flatMap((p) => {
    const sx = parseNumber(p.squaresX);
    const sy = parseNumber(p.squaresY);
    const f = parseNumber(p.firstId);
    return sx !== null && sy !== null && f !== null ? [[p.name, { squares: [sx, sy] as [number, number], first_marker_id: f }]] : [];
  }));
  const move = (i: number, d: number) => {
    const o = [...order];
    const j = i + d;
    if (j < 0 || j >= o.length) return;
    [o[i], o[j]] = [o[j], o[i]];
    dispatch({ type: 'setChainOrder', order: o });
  };
  return (
    <div>
      <p className="hint">
        In chain order: the first plate is the reference plate P0 (it carries the nests), the last the plate the robot camera observes. Plates shown in one image must not share marker ids.
      </p>
      {plates.map((p, i) => (
        <PlateForm key={p.name} plate={p} index={i} count={plates.length} locked={props.locked} geo={geo} onMove={(d) => move(i, d)} />
      ))}
      {!props.locked && (
        <button
          type="button"
          className="btn"
          data-testid="add-plate"
          onClick={() => {
            let k = plates.length;
            while (state.setup.plates.some((p) => p.name === `P${k}`)) k++;
            const plate: PlateDraft = { ...DEFAULT_PLATE, name: `P${k}`, firstId: String(nextFirstId(geo)) };
            dispatch({ type: 'addPlate', plate });
          }}
        >
          + Add a plate
        </button>
      )}
    </div>
  );
}

function PlateForm(props: { plate: PlateDraft; index: number; count: number; locked: boolean; geo: Record<string, { squares: [number, number]; first_marker_id: number }>; onMove: (d: number) => void }) {
  const { state, dispatch } = useWizard();
  const p = props.plate;
  const set = (patch: Partial<PlateDraft>) => dispatch({ type: 'setPlate', name: p.name, patch });
  const g = props.geo[p.name];
  const role = props.index === 0 ? 'reference plate' : props.index === props.count - 1 ? 'observed plate' : 'intermediate plate';
  let problem: string | null = null;
  try {
    plateSpec(p);
  } catch (e) {
    problem = (e as Error).message;
  }
  const clash = setupProblems(state).find((e) => e.field === `plates.${p.name}.firstId` && e.message.includes('overlap'));
  return (
    <fieldset className="fieldset" data-testid={`plate-${p.name}`} disabled={props.locked}>
      <legend>
        <span className="sw" style={{ display: 'inline-block', width: 12, height: 12, borderRadius: 3, background: plateColour(p.name, state.setup.chainOrder), marginRight: 6 }} />
        {p.name} — {role}
      </legend>
      <div className="grid" style={{ gridTemplateColumns: 'repeat(auto-fit, minmax(min(100%, 120px), 1fr))' }}>
        <TextField label="Squares x" numeric value={p.squaresX} testid={`plate-${p.name}-sx`} onChange={(v) => set({ squaresX: v })} />
        <TextField label="Squares y" numeric value={p.squaresY} testid={`plate-${p.name}-sy`} onChange={(v) => set({ squaresY: v })} />
        <TextField label="Square [mm]" numeric value={p.squareMm} testid={`plate-${p.name}-square`} onChange={(v) => set({ squareMm: v })} />
        <TextField label="Marker [mm]" numeric value={p.markerMm} testid={`plate-${p.name}-marker`} onChange={(v) => set({ markerMm: v })} />
        <label className="field">
          <span className="lbl">Dictionary</span>
          <select value={p.dictionary} data-testid={`plate-${p.name}-dict`} title={p.dictionary} style={{ width: '100%', minWidth: 0 }} onChange={(e) => set({ dictionary: e.target.value })}>
            {Object.keys(DICTIONARY_SIZES).map((d) => <option key={d} value={d}>{dictionaryLabel(d)}</option>)}
          </select>
        </label>
        <TextField label="First marker id" numeric value={p.firstId} testid={`plate-${p.name}-first`} invalid={!!clash} onChange={(v) => set({ firstId: v })} />
      </div>
      <div className="row" style={{ alignItems: 'center' }}>
        <label className="check">
          <input type="checkbox" checked={p.legacy} data-testid={`plate-${p.name}-legacy`} onChange={(e) => set({ legacy: e.target.checked })} />
          Legacy pattern (OpenCV &lt; 4.6)
        </label>
        <span className="hint" data-testid={`plate-${p.name}-range`}>
          {g ? `${markerCount(g)} markers, ids ${idRange(g)[0]}–${idRange(g)[1]}` : ''}
        </span>
        <span className="spacer" />
        {!props.locked && (
          <>
            <button type="button" className="btn small" aria-label={`Move ${p.name} earlier in the chain`} disabled={props.index === 0} onClick={() => props.onMove(-1)}>↑</button>
            <button type="button" className="btn small" aria-label={`Move ${p.name} later in the chain`} disabled={props.index === props.count - 1} onClick={() => props.onMove(1)}>↓</button>
            <button type="button" className="btn small danger" data-testid={`plate-${p.name}-remove`} disabled={props.count <= 1} onClick={() => dispatch({ type: 'removePlate', name: p.name })}>Remove</button>
          </>
        )}
      </div>
      {problem && <p className="hint" style={{ color: 'var(--bad)' }}>{problem}</p>}
      {clash && <p className="hint" style={{ color: 'var(--bad)' }} data-testid={`plate-${p.name}-clash`}>{clash.message}</p>}
      <BoardPrint name={p.name} spec={problem ? null : specOrNull(p)} testid={`plate-${p.name}-board`} />
    </fieldset>
  );
}

/** "DICT_5X5_1000" → "5×5, 1000 markers": the distinguishing part first, so a narrow select
 * never shows DICT_5X5_100 for DICT_5X5_1000. */
export function dictionaryLabel(d: string): string {
  const m = /^DICT_(\d)X\d_(\d+)$/.exec(d);
  if (m) return `${m[1]}×${m[1]}, ${m[2]} markers`;
  return `${d.replace(/^DICT_/, '').replace(/_/g, ' ')} (${DICTIONARY_SIZES[d] ?? '?'} markers)`;
}

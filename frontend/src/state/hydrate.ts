/** The wizard state of a session as the service knows it (GET /api/sessions/{id}), and the merge
 * of that with the tablet's local draft: the server owns what was sent (images, detections,
 * captures, shots, job, result); the draft keeps what was typed but not sent yet. Pure. */
import type { components } from '../api/schema';
import { fmt } from '../lib/units';
import {
  DEFAULT_PLATE, EMPTY3, emptyCamera, initialState, linksFor, wizardReducer, type Action,
  type CameraDraft, type CaptureDraft, type LinkDraft, type PlateDraft, type PlateFound, type PoseDraft, type ShotDraft, type StepIndex, type Vec3Text, type WizardState,
} from './wizard';

type S = components['schemas'];
type Detail = S['SessionDetail'];
type Detections = S['ImageDetections'];

const str = (v: number | null | undefined) => (v === null || v === undefined ? '' : String(v));
const v3 = (v: readonly number[] | null | undefined): Vec3Text => (v ? [str(v[0]), str(v[1]), str(v[2])] : [...EMPTY3]);

export function cameraDraft(key: string, spec: S['CameraSpec'], source?: string | null, id?: number): CameraDraft {
  const role: CameraDraft['role'] = key === 'aux' ? 'aux' : key === 'robot' ? 'robot' : 'other';
  return {
    ...emptyCamera(key, role),
    width: str(spec.width),
    height: str(spec.height),
    fx: str(spec.K[0][0]),
    fy: str(spec.K[1][1]),
    cx: str(spec.K[0][2]),
    cy: str(spec.K[1][2]),
    dist: (spec.dist ?? []).join(', '),
    source: source ?? spec.source ?? 'from the service',
    serverId: id !== undefined ? String(id) : null,
  };
}

export function plateDraft(name: string, spec: S['PlateSpec'], id?: number): PlateDraft {
  return {
    ...DEFAULT_PLATE,
    name,
    squaresX: str(spec.squares[0]),
    squaresY: str(spec.squares[1]),
    squareMm: str(spec.square_mm),
    markerMm: str(spec.marker_mm),
    dictionary: spec.dictionary,
    firstId: str(spec.first_marker_id ?? 0),
    legacy: !!spec.legacy_pattern,
    serverId: id !== undefined ? String(id) : null,
  };
}

/** Plates from the reference plate along the chain links; unlinked plates follow by name. */
export function chainOrder(reference: string, plates: string[], links: { plates: readonly [string, string] | string[] }[]): string[] {
  const order = [reference];
  const pairs = links.map((l) => [l.plates[0], l.plates[1]] as [string, string]);
  for (;;) {
    const last = order[order.length - 1];
    const next = pairs.find(([a, b]) => (a === last && !order.includes(b)) || (b === last && !order.includes(a)));
    if (!next) break;
    order.push(next[0] === last ? next[1] : next[0]);
  }
  for (const p of [...plates].sort()) if (!order.includes(p)) order.push(p);
  return order;
}

export interface LinkJudgement {
  found: PlateFound[];
  flags: { code: string; message: string }[];
}

/** What the operator sees of a chain image's detections: the plates found, and what to do. */
/** The file name the operator uploaded, without the bundle folder ("chain/02.png" → "02.png"). */
export function baseName(name: string): string {
  return name.split('/').pop() || name;
}

export function judgeDetections(d: Detections | null | undefined, expected: [string, string], weakRmsPx = 0.5,
  links: readonly (readonly [string, string])[] = []): LinkJudgement {
  if (!d) return { found: [], flags: [{ code: 'pending', message: 'no detection yet' }] };
  const found: PlateFound[] = d.detections
    .filter((x) => x.n_corners > 0)
    .map((x) => ({ plate: x.plate, corners: x.n_corners, rms_px: x.rms_px ?? null, points: x.corners_px.map((p) => [p[0], p[1]] as [number, number]) }));
  const flags: LinkJudgement['flags'] = [];
  const seen = d.detections.filter((x) => x.n_corners > 0).map((x) => x.plate);
  const others = seen.filter((p) => !expected.includes(p));
  // Plates with a usable pose (GET /api/images/{id}/detections reports found only for expected plates).
  const ok = new Set(d.detections.filter((x) => x.pose_ok && x.n_corners > 0).map((x) => x.plate));
  const missing = expected.filter((p) => !ok.has(p));
  // Swapped: none of the link's plates is usable but others are: likely the image of another link.
  if (missing.length === expected.length && others.some((p) => ok.has(p))) {
    flags.push({
      code: 'swapped',
      message: `This image shows ${others.join(' and ')} instead of ${missing.join(' and ')}: it may belong to another link. Upload the image that shows ${expected.join(' and ')}.`,
    });
  } else if (missing.length) {
    const seenOk = seen.filter((p) => ok.has(p));
    for (const p of missing) {
      const det = d.detections.find((x) => x.plate === p);
      const why = det?.pose_error ? ` (${det.pose_error})` : det && det.n_corners > 0 ? ` (only ${det.n_corners} corners)` : '';
      const wrong = others.filter((o) => ok.has(o));
      // Another plate is in view: name the link this image belongs to, if there is one.
      const k = wrong.length ? links.findIndex((l) => l.every((x) => seenOk.includes(x)) && !(l[0] === expected[0] && l[1] === expected[1])) : -1;
      const instead = wrong.length
        ? ` ${wrong.join(' and ')} ${wrong.length === 1 ? 'was' : 'were'} detected instead${k >= 0 ? `: this image shows link ${k + 1} (${links[k][0]} → ${links[k][1]}), not ${expected[0]} → ${expected[1]}` : ''}.`
        : '';
      flags.push({
        code: 'missing',
        message: `${p} was not found${why}.${instead} Show both plates ${expected.join(' and ')} fully in the image; move the camera closer or improve the lighting.`,
      });
    }
  }
  for (const x of d.detections) {
    if (!expected.includes(x.plate) || !ok.has(x.plate)) continue;
    const few = x.n_corners < Math.max(8, 0.25 * (x.n_corners_total || 0));
    if (x.rms_px !== null && x.rms_px !== undefined && x.rms_px > weakRmsPx) {
      flags.push({ code: 'weak', message: `${x.plate}: reprojection RMS ${fmt(x.rms_px, 2)} px is high. Check focus and motion blur, then retake.` });
    } else if (few) {
      flags.push({ code: 'weak', message: `${x.plate}: only ${x.n_corners} of ${x.n_corners_total} corners seen. Move the camera closer or show the whole plate.` });
    }
  }
  return { found, flags };
}

function pose(p: S['PoseReading']): PoseDraft {
  if (p.H_tcs_rcs) {
    return { kind: 'matrix', matrix: p.H_tcs_rcs.map((r) => r.join(' ')).join('\n'), unit: 'mm' };
  }
  const imu = (p.yaw_deg === null || p.yaw_deg === undefined) && p.imu_yaw_deg !== null && p.imu_yaw_deg !== undefined;
  return { kind: 'reflector_yaw', reflector: v3(p.reflector_tcs ?? null), unit: 'mm', yaw: str(p.yaw_deg ?? p.imu_yaw_deg ?? null), angleUnit: 'deg', ...(imu ? { imu: true } : {}) };
}

/** The session as the server knows it, in the wizard's shape. */
export function fromServer(d: Detail): WizardState {
  const base = initialState();
  const obj = d.object;
  const cameras = Object.entries(d.cameras).map(([k, c]) => cameraDraft(k, c.spec, c.source, c.id));
  const plates = Object.entries(obj.plates).map(([k, p]) => plateDraft(k, p.spec, p.id));
  const order = chainOrder(obj.reference_plate, plates.map((p) => p.name), obj.chain);
  const camSize = (key: string) => {
    const c = d.cameras[key] ?? obj.cameras[key];
    return c ? { width: c.spec.width, height: c.spec.height } : {};
  };
  const auxKey = cameras.find((c) => c.role === 'aux')?.key ?? obj.chain[0]?.camera ?? 'aux';
  const pairs = order.slice(1).map((p, i) => [order[i], p] as [string, string]);
  // Every stored image of a link, in the service's order (a link may have 2 or 3 images).
  const serverLinks: LinkDraft[] = [];
  for (const l of obj.chain) {
    const plates: [string, string] = [l.plates[0], l.plates[1]];
    const j = judgeDetections(l.detection, plates, 0.5, pairs);
    const img = {
      image: { imageId: String(l.image_id), fileName: baseName(l.filename), itemId: String(l.id), itemIndex: l.index, ...camSize(l.camera) },
      found: j.found,
      flags: j.flags.filter((f) => f.code !== 'pending'),
      detected: !!l.detection,
    };
    const link = serverLinks.find((x) => x.plates[0] === plates[0] && x.plates[1] === plates[1]);
    if (link) link.images.push(img);
    else serverLinks.push({ plates, camera: l.camera, images: [img] });
  }
  const links = linksFor(order, auxKey, serverLinks);
  const given = Object.keys(obj.nests_in_reference_plate ?? {});
  const stereoNames = Array.from(new Set((obj.nest_stereo?.images ?? []).flatMap((i) => Object.keys(i.nests_px))));
  const names = given.length ? given : stereoNames.length ? stereoNames : base.nests.names;
  const tracker: Record<string, Vec3Text> = {};
  let trackerUnit: WizardState['nests']['trackerUnit'] = '';
  for (const r of obj.tracker_nests) {
    // The newest reading per nest counts; keep it as entered with its unit.
    tracker[r.point_name] = v3(r.value);
    trackerUnit = (r.units as WizardState['nests']['trackerUnit']) || trackerUnit;
  }
  // Mixed units: fall back to the mm values.
  const units = new Set(obj.tracker_nests.map((r) => r.units));
  if (units.size > 1) {
    for (const r of obj.tracker_nests) tracker[r.point_name] = v3(r.value_mm);
    trackerUnit = 'mm';
  }
  const allNames = Array.from(new Set([...names, ...(given.length || stereoNames.length ? Object.keys(tracker) : [])]));
  const captures: CaptureDraft[] = d.captures.map((c) => ({
    id: `srv-cap-${c.id}`,
    image: { imageId: String(c.image_id), fileName: baseName(c.filename), itemId: String(c.id), itemIndex: c.index, ...camSize(c.camera) },
    plate: c.plate,
    camera: c.camera,
    pose: pose(c.robot_pose),
  }));
  const shots: ShotDraft[] = (d.evaluation?.shots ?? []).map((s) => ({
    id: `srv-shot-${s.id}`,
    itemId: String(s.id),
    itemIndex: s.index,
    image: s.image_id !== null && s.image_id !== undefined
      ? { imageId: String(s.image_id), fileName: baseName(s.filename ?? `shot ${s.index + 1}`), itemId: String(s.id), itemIndex: s.index, ...camSize(s.camera ?? captures[0]?.camera ?? 'robot') }
      : null,
    pose: pose(s.robot_pose),
    point: [s.point_px[0], s.point_px[1]],
  }));
  const latestJob = d.jobs.length ? d.jobs[d.jobs.length - 1] : null;
  return {
    ...base,
    sessionId: String(d.id),
    readOnly: d.state === 'finalised' || !!d.finalised,
    name: d.name ?? '',
    setup: {
      robotName: d.robot_detail.name ?? d.robot.name ?? `robot ${d.robot.id}`,
      robotId: String(d.robot.id),
      reflectorRcs: v3(d.robot_detail.reflector_rcs),
      reflectorUnit: 'mm',
      cameras: cameras.length ? cameras : base.setup.cameras,
      plates,
      chainOrder: order,
    },
    chain: { links },
    nests: {
      ...base.nests,
      mode: obj.nest_source === 'stereo' ? 'stereo' : 'certificate',
      names: allNames,
      certificate: Object.fromEntries(allNames.map((n) => [n, v3(obj.nests_in_reference_plate?.[n] ?? null)])),
      certificateUnit: 'mm',
      stereo: {
        camera: obj.nest_stereo?.camera ?? auxKey,
        reflectorOffset: str(obj.nest_stereo?.reflector_offset_mm ?? 0),
        images: (obj.nest_stereo?.images ?? []).map((i) => ({
          image: { imageId: String(i.image_id), fileName: baseName(i.filename), itemId: String(i.id), itemIndex: i.index, ...camSize(i.camera ?? obj.nest_stereo?.camera ?? auxKey) },
          taps: Object.fromEntries(allNames.map((n) => [n, i.nests_px[n] ? [i.nests_px[n][0], i.nests_px[n][1]] as [number, number] : null])),
        })),
      },
      tracker: Object.fromEntries(allNames.map((n) => [n, tracker[n] ?? [...EMPTY3]])),
      trackerUnit,
    },
    captures,
    evaluation: {
      reference: v3(d.evaluation?.reference_point_tcs ?? null),
      unit: d.evaluation?.reference_point_tcs ? 'mm' : '',
      shots,
    },
    job: latestJob ? { id: String(latestJob.job_id ?? latestJob.id), state: latestJob.state, progress: latestJob.progress, message: latestJob.message, error: jobErrorText(latestJob.error) } : null,
  };
}

/** A job's error as one line: "field: message" (never "[object Object]" or raw JSON). */
export function jobErrorText(e: unknown): string | null {
  if (!e) return null;
  if (typeof e === 'string') return e;
  if (typeof e === 'object') {
    const o = e as Record<string, unknown>;
    const msg = typeof o.message === 'string' ? o.message : JSON.stringify(o);
    const where = [o.file, o.field].filter((x) => typeof x === 'string' && x).join(': ');
    return where && !msg.includes(String(o.field ?? '')) ? `${where}: ${msg}` : msg;
  }
  return String(e);
}

const filled = (m: Record<string, Vec3Text>) => Object.values(m).some((v) => v.some((x) => x.trim() !== ''));

/** Merge the server's view with the local draft: what was typed on this tablet wins (it is what the
 * operator saw last), uploads and computed items come from the server. */
export function mergeDraft(server: WizardState, draft: WizardState | null, step?: StepIndex): WizardState {
  if (!draft || draft.sessionId !== server.sessionId) return { ...server, step: step ?? server.step };
  // Items already added to the service come from the server's list only.
  const localCaptures = draft.captures.filter((c) => !c.id.startsWith('srv-') && !c.image?.itemId);
  const localShots = draft.evaluation.shots.filter((s) => !s.id.startsWith('srv-') && !s.itemId && !s.image?.itemId);
  const dn = draft.nests;
  const sn = server.nests;
  const useDraftNests = filled(dn.certificate) || dn.mode === 'stereo';
  // A refusal shown on a link stays until the operator's next upload there.
  const linkError = (l: LinkDraft) => draft.chain.links.find((d) => d.plates[0] === l.plates[0] && d.plates[1] === l.plates[1])?.error ?? null;
  return {
    ...server,
    step: step ?? draft.step,
    name: draft.name || server.name,
    chain: { links: server.chain.links.map((l) => ({ ...l, error: linkError(l) })) },
    nests: {
      ...sn,
      mode: sn.stereo.images.length ? 'stereo' : useDraftNests ? dn.mode : sn.mode,
      names: useDraftNests || filled(dn.tracker) || !filled(sn.certificate) ? dn.names : sn.names,
      certificate: filled(dn.certificate) ? dn.certificate : sn.certificate,
      certificateUnit: filled(dn.certificate) ? dn.certificateUnit : sn.certificateUnit,
      tracker: filled(dn.tracker) ? dn.tracker : sn.tracker,
      trackerUnit: filled(dn.tracker) ? dn.trackerUnit : sn.trackerUnit,
      toleranceMm: dn.toleranceMm,
      stereo: {
        ...sn.stereo,
        reflectorOffset: dn.stereo.reflectorOffset || sn.stereo.reflectorOffset,
        images: sn.stereo.images.length ? sn.stereo.images : dn.stereo.images,
      },
    },
    captures: [...server.captures, ...localCaptures],
    evaluation: {
      reference: filled({ r: draft.evaluation.reference }) ? draft.evaluation.reference : server.evaluation.reference,
      unit: filled({ r: draft.evaluation.reference }) ? draft.evaluation.unit : server.evaluation.unit,
      shots: [...server.evaluation.shots, ...localShots],
    },
    result: server.result ?? draft.result,
  };
}

/** The wizard reducer plus the arrival of the server's view, merged with the state current at that
 * moment (so an edit made while the request was in flight is not lost). */
export type SessionAction =
  | Action
  | { type: 'server'; server: WizardState; fallbackDraft: WizardState | null; readOnly: boolean; result: unknown | null }
  /** Drop this tablet's edits: the page shows what the service holds. */
  | { type: 'discard'; server: WizardState; readOnly: boolean; result: unknown | null };

export function sessionReducer(s: WizardState, a: SessionAction): WizardState {
  if (a.type === 'discard') {
    return { ...a.server, step: s.step, readOnly: a.readOnly, result: a.result ?? null, notice: { kind: 'info', text: 'Your edits on this tablet were discarded: the page shows what the service holds.' } };
  }
  if (a.type !== 'server') return wizardReducer(s, a);
  const draft = s.sessionId === a.server.sessionId ? s : a.fallbackDraft;
  const merged = mergeDraft({ ...a.server, result: a.result }, draft, s.step);
  return { ...merged, readOnly: a.readOnly, result: a.result ?? null, notice: s.notice };
}

/** The wizard's state: a pure reducer over what the operator has entered (as typed, so a reload
 * restores the screen exactly) and what the service has told us (image ids, detections, job,
 * result). Numbers are kept as strings together with their unit; they are converted to mm / deg
 * only when sent (see ./convert.ts); the service's view is merged in by ./hydrate.ts. A unit switch
 * keeps the numbers (they were typed in the new unit) unless the operator asks to convert them
 * ('convertUnit': 66.52° becomes 1.161 rad). */
import { convertAngle, convertLength, isAngleUnit, isLengthUnit, parseNumber, type AngleUnit, type LengthUnit } from '../lib/units';

/** A typed number in unit `from`, typed again in unit `to` (12 significant digits; text that is
 * not a number, or an unknown unit, is kept as typed). */
export function convertText(text: string, from: string, to: string): string {
  if (from === to || text.trim() === '') return text;
  const v = parseNumber(text);
  if (v === null) return text;
  let out: number;
  if (isLengthUnit(from) && isLengthUnit(to)) out = convertLength(v, from, to);
  else if (isAngleUnit(from) && isAngleUnit(to)) out = convertAngle(v, from, to);
  else return text;
  return String(Number(out.toPrecision(12)));
}
export const convertVec = (v: Vec3Text, from: string, to: string): Vec3Text => v.map((x) => convertText(x, from, to)) as Vec3Text;
const convertVecs = (m: Record<string, Vec3Text>, from: string, to: string) =>
  Object.fromEntries(Object.entries(m).map(([k, v]) => [k, convertVec(v, from, to)])) as Record<string, Vec3Text>;



export const STEPS = [
  { key: 'setup', title: 'Set-up', short: 'Set-up' },
  { key: 'chain', title: 'Chain images', short: 'Chain' },
  { key: 'nests', title: 'Nest measurement', short: 'Nests' },
  { key: 'capture', title: 'Robot capture', short: 'Capture' },
  { key: 'evaluation', title: 'Evaluation', short: 'Evaluation' },
  { key: 'result', title: 'Result', short: 'Result' },
] as const;
export type StepIndex = 0 | 1 | 2 | 3 | 4 | 5;

export type Vec3Text = [string, string, string];
export const EMPTY3: Vec3Text = ['', '', ''];

export interface CameraDraft {
  key: string; // name in the bundle: "aux", "robot"
  role: 'aux' | 'robot' | 'other';
  width: string;
  height: string;
  fx: string;
  fy: string;
  cx: string;
  cy: string;
  dist: string; // comma/space separated coefficients
  source: string;
  serverId?: string | null;
}

export interface PlateDraft {
  name: string;
  squaresX: string;
  squaresY: string;
  squareMm: string;
  markerMm: string;
  dictionary: string;
  firstId: string;
  legacy: boolean;
  serverId?: string | null;
}

export interface PlateFound {
  plate: string;
  corners: number;
  rms_px: number | null;
  /** Detected corners (image pixels) for drawing over the preview. */
  points?: [number, number][];
  /** Outline (image pixels) when the service gives one. */
  outline?: [number, number][];
}

export interface ImageRef {
  imageId: string;
  fileName: string;
  width?: number;
  height?: number;
  /** Stable id on the service of the item the image belongs to (chain image, capture, shot,
   * stereo image), if it was sent; edits and removals send it as expected_id. */
  itemId?: string | null;
  /** Position of the item in the service's list when it was read (the path of edits). */
  itemIndex?: number;
}

export type Flag = { code: string; message: string };

/** One stored (or uploading) image of a chain link with what was detected in it. */
export interface LinkImage {
  image: ImageRef;
  found: PlateFound[];
  /** Flags from the service or computed here: missing / swapped / weak, with advice. */
  flags: Flag[];
  /** The detections of the image have been read (or none are stored yet). */
  detected?: boolean;
}

/** A link of the chain with every image of it (the joint adjustment and the print-scale
 * estimation use a second or third image of a link). */
export interface LinkDraft {
  plates: [string, string];
  camera: string;
  images: LinkImage[];
  uploading?: boolean;
  error?: string | null;
}

/** An image that cannot link its two plates (a plate missing, or another link's image). */
export function unusable(i: LinkImage): boolean {
  return i.flags.some((f) => f.code === 'missing' || f.code === 'swapped');
}

export type PoseDraft =
  /** yaw: heading of the RCS x axis about TCS z; with imu, the IMU's heading (aligned to TCS by
   * the heading-alignment readings of the session). */
  | { kind: 'reflector_yaw'; reflector: Vec3Text; unit: LengthUnit; yaw: string; angleUnit: AngleUnit; imu?: boolean }
  | { kind: 'matrix'; matrix: string; unit: LengthUnit };

export interface CaptureDraft {
  id: string; // local id
  image: ImageRef | null;
  plate: string;
  camera: string;
  pose: PoseDraft;
  error?: string | null;
}

export interface ShotDraft {
  id: string;
  /** Stable id of the shot on the service once added, and its position when read. */
  itemId?: string | null;
  itemIndex?: number;
  image: ImageRef | null;
  pose: PoseDraft;
  point: [number, number] | null;
  error?: string | null;
}

export interface StereoImageDraft {
  image: ImageRef;
  taps: Record<string, [number, number] | null>;
}

export interface JobState {
  id: string;
  state: 'queued' | 'running' | 'succeeded' | 'failed';
  progress: number;
  message?: string | null;
  error?: string | null;
}

export interface WizardState {
  version: 1;
  sessionId: string | null;
  readOnly: boolean;
  step: StepIndex;
  name: string;
  setup: {
    robotName: string;
    robotId: string | null;
    reflectorRcs: Vec3Text;
    reflectorUnit: LengthUnit;
    cameras: CameraDraft[];
    plates: PlateDraft[];
    /** Plate order from the reference plate to the observed plate. */
    chainOrder: string[];
  };
  chain: { links: LinkDraft[] };
  nests: {
    mode: 'certificate' | 'stereo';
    names: string[];
    certificate: Record<string, Vec3Text>;
    certificateUnit: LengthUnit;
    stereo: { images: StereoImageDraft[]; reflectorOffset: string; camera: string };
    tracker: Record<string, Vec3Text>;
    /** The unit of the tracker readings; '' until the operator chooses one. */
    trackerUnit: LengthUnit | '';
    toleranceMm: string;
  };
  captures: CaptureDraft[];
  evaluation: { reference: Vec3Text; unit: LengthUnit | ''; shots: ShotDraft[] };
  job: JobState | null;
  /** Latest chaincal-result/1 document from the service. */
  result: unknown | null;
  /** Message of the last refused request, shown until the next change. */
  notice: { kind: 'error' | 'info'; text: string } | null;
}

export const DEFAULT_PLATE: Omit<PlateDraft, 'name' | 'firstId'> = {
  squaresX: '10', squaresY: '7', squareMm: '15', markerMm: '11', dictionary: 'DICT_5X5_1000', legacy: false,
};

export function defaultPose(): PoseDraft {
  return { kind: 'reflector_yaw', reflector: [...EMPTY3], unit: 'mm', yaw: '', angleUnit: 'deg' };
}

export function emptyCamera(key: string, role: CameraDraft['role']): CameraDraft {
  return { key, role, width: '', height: '', fx: '', fy: '', cx: '', cy: '', dist: '', source: 'entered by hand' };
}

let idCounter = 0;
/** Local ids for list items; deterministic within a run for tests. */
export function localId(prefix: string): string {
  idCounter += 1;
  return `${prefix}-${Date.now().toString(36)}-${idCounter}`;
}

export function linksFor(order: string[], camera: string, old: LinkDraft[] = []): LinkDraft[] {
  const out: LinkDraft[] = [];
  for (let i = 1; i < order.length; i++) {
    const plates: [string, string] = [order[i - 1], order[i]];
    const prev = old.find((l) => l.plates[0] === plates[0] && l.plates[1] === plates[1]);
    out.push(prev ?? { plates, camera, images: [] });
  }
  return out;
}

export function initialState(): WizardState {
  const plates: PlateDraft[] = [
    { name: 'P0', ...DEFAULT_PLATE, firstId: '0' },
    { name: 'P1', ...DEFAULT_PLATE, firstId: '35' },
  ];
  const chainOrder = ['P0', 'P1'];
  return {
    version: 1,
    sessionId: null,
    readOnly: false,
    step: 0,
    name: '',
    setup: {
      robotName: '',
      robotId: null,
      reflectorRcs: [...EMPTY3],
      reflectorUnit: 'mm',
      cameras: [emptyCamera('aux', 'aux'), emptyCamera('robot', 'robot')],
      plates,
      chainOrder,
    },
    chain: { links: linksFor(chainOrder, 'aux') },
    nests: {
      mode: 'certificate',
      names: ['r', 'g', 'b'],
      certificate: { r: [...EMPTY3], g: [...EMPTY3], b: [...EMPTY3] },
      certificateUnit: 'mm',
      stereo: { images: [], reflectorOffset: '0', camera: 'aux' },
      tracker: { r: [...EMPTY3], g: [...EMPTY3], b: [...EMPTY3] },
      trackerUnit: '',
      toleranceMm: '0.5',
    },
    captures: [],
    evaluation: { reference: [...EMPTY3], unit: '', shots: [] },
    job: null,
    result: null,
    notice: null,
  };
}

export type Action =
  | { type: 'load'; state: WizardState }
  | { type: 'reset' }
  | { type: 'goto'; step: StepIndex }
  | { type: 'setSession'; sessionId: string; readOnly?: boolean }
  | { type: 'setName'; name: string }
  | { type: 'setRobot'; name?: string; robotId?: string | null; reflector?: Vec3Text; unit?: LengthUnit }
  | { type: 'setCamera'; key: string; patch: Partial<CameraDraft> }
  | { type: 'addCamera'; key: string; role: CameraDraft['role'] }
  | { type: 'removeCamera'; key: string }
  | { type: 'setPlate'; name: string; patch: Partial<PlateDraft> }
  | { type: 'addPlate'; plate: PlateDraft }
  | { type: 'removePlate'; name: string }
  | { type: 'setChainOrder'; order: string[] }
  | { type: 'linkUploading'; index: number }
  /** A stored image of the link: it replaces the image `replaces` (an itemId), else is added. */
  | { type: 'linkResult'; index: number; image: ImageRef; found: PlateFound[]; flags: Flag[]; replaces?: string | null }
  | { type: 'linkError'; index: number; error: string | null }
  /** Detections read from the service for an image already stored (not an input change). */
  | { type: 'linkDetections'; index: number; imageId: string; found: PlateFound[]; flags: Flag[] }
  /** One image of the link removed (by its itemId). */
  | { type: 'clearLink'; index: number; itemId: string }
  | { type: 'setNestMode'; mode: 'certificate' | 'stereo' }
  | { type: 'setNestNames'; names: string[] }
  | { type: 'setCertificate'; nest: string; value: Vec3Text }
  | { type: 'setCertificateUnit'; unit: LengthUnit }
  | { type: 'setTracker'; nest: string; value: Vec3Text }
  | { type: 'setTrackerAll'; values: Record<string, Vec3Text>; unit?: LengthUnit }
  | { type: 'setTrackerUnit'; unit: LengthUnit | '' }
  | { type: 'setTolerance'; value: string }
  | { type: 'addStereoImage'; image: ImageRef }
  | { type: 'removeStereoImage'; imageId: string }
  | { type: 'setStereoTap'; imageId: string; nest: string; point: [number, number] | null }
  | { type: 'setStereoOffset'; value: string }
  | { type: 'addCapture'; plate: string; camera: string }
  | { type: 'setCapture'; id: string; patch: Partial<Omit<CaptureDraft, 'id'>> }
  | { type: 'removeCapture'; id: string }
  | { type: 'setReference'; value: Vec3Text; unit?: LengthUnit | '' }
  /** Convert the numbers typed in unit `from` to the (already chosen) unit `to`. */
  | { type: 'convertUnit'; target: 'robot' | 'certificate' | 'tracker' | 'reference'; from: string; to: string }
  | { type: 'addShot' }
  | { type: 'setShot'; id: string; patch: Partial<Omit<ShotDraft, 'id'>> }
  | { type: 'removeShot'; id: string }
  | { type: 'job'; job: JobState | null }
  | { type: 'result'; result: unknown | null }
  | { type: 'notice'; notice: WizardState['notice'] };

function blankNests(names: string[], old: Record<string, Vec3Text>): Record<string, Vec3Text> {
  const out: Record<string, Vec3Text> = {};
  for (const n of names) out[n] = old[n] ?? [...EMPTY3];
  return out;
}

/** Everything that changes the inputs of the calibration invalidates a computed result. */
const INPUT_ACTIONS = new Set<Action['type']>([
  'setRobot', 'setCamera', 'addCamera', 'removeCamera', 'setPlate', 'addPlate', 'removePlate', 'setChainOrder',
  'linkResult', 'clearLink', 'setNestMode', 'setNestNames', 'setCertificate', 'setCertificateUnit', 'setTracker',
  'setTrackerAll', 'setTrackerUnit', 'addStereoImage', 'removeStereoImage', 'setStereoTap', 'setStereoOffset',
  'addCapture', 'setCapture', 'removeCapture', 'convertUnit',
]);

function apply(s: WizardState, a: Action): WizardState {
  switch (a.type) {
    case 'load':
      return { ...initialState(), ...a.state, notice: null };
    case 'reset':
      return initialState();
    case 'goto':
      return { ...s, step: a.step, notice: null };
    case 'setSession':
      return { ...s, sessionId: a.sessionId, readOnly: a.readOnly ?? s.readOnly };
    case 'setName':
      return { ...s, name: a.name };
    case 'setRobot':
      return {
        ...s,
        setup: {
          ...s.setup,
          robotName: a.name ?? s.setup.robotName,
          robotId: a.robotId !== undefined ? a.robotId : s.setup.robotId,
          reflectorRcs: a.reflector ?? s.setup.reflectorRcs,
          reflectorUnit: a.unit ?? s.setup.reflectorUnit,
        },
      };
    case 'setCamera':
      return {
        ...s,
        setup: { ...s.setup, cameras: s.setup.cameras.map((c) => (c.key === a.key ? { ...c, ...a.patch, key: c.key } : c)) },
      };
    case 'addCamera':
      if (s.setup.cameras.some((c) => c.key === a.key)) return s;
      return { ...s, setup: { ...s.setup, cameras: [...s.setup.cameras, emptyCamera(a.key, a.role)] } };
    case 'removeCamera':
      return { ...s, setup: { ...s.setup, cameras: s.setup.cameras.filter((c) => c.key !== a.key) } };
    case 'setPlate': {
      const plates = s.setup.plates.map((p) => (p.name === a.name ? { ...p, ...a.patch } : p));
      // A rename carries through the chain order, links and captures.
      const newName = a.patch.name;
      if (newName && newName !== a.name) {
        if (s.setup.plates.some((p) => p.name === newName)) return s;
        const ren = (n: string) => (n === a.name ? newName : n);
        const order = s.setup.chainOrder.map(ren);
        return {
          ...s,
          setup: { ...s.setup, plates, chainOrder: order },
          chain: { links: s.chain.links.map((l) => ({ ...l, plates: [ren(l.plates[0]), ren(l.plates[1])] })) },
          captures: s.captures.map((c) => ({ ...c, plate: ren(c.plate) })),
        };
      }
      return { ...s, setup: { ...s.setup, plates } };
    }
    case 'addPlate': {
      if (s.setup.plates.some((p) => p.name === a.plate.name)) return s;
      const order = [...s.setup.chainOrder, a.plate.name];
      const camera = s.chain.links[0]?.camera ?? auxCameraKey(s);
      return {
        ...s,
        setup: { ...s.setup, plates: [...s.setup.plates, a.plate], chainOrder: order },
        chain: { links: linksFor(order, camera, s.chain.links) },
        captures: s.captures.map((c) => ({ ...c, plate: order[order.length - 1] })),
      };
    }
    case 'removePlate': {
      if (s.setup.plates.length <= 1) return s;
      const order = s.setup.chainOrder.filter((n) => n !== a.name);
      const camera = s.chain.links[0]?.camera ?? auxCameraKey(s);
      return {
        ...s,
        setup: { ...s.setup, plates: s.setup.plates.filter((p) => p.name !== a.name), chainOrder: order },
        chain: { links: linksFor(order, camera, s.chain.links) },
        captures: s.captures.map((c) => (c.plate === a.name ? { ...c, plate: order[order.length - 1] } : c)),
      };
    }
    case 'setChainOrder': {
      const camera = s.chain.links[0]?.camera ?? auxCameraKey(s);
      return { ...s, setup: { ...s.setup, chainOrder: a.order }, chain: { links: linksFor(a.order, camera, s.chain.links) } };
    }
    case 'linkUploading':
      return mapLink(s, a.index, (l) => ({ ...l, uploading: true, error: null }));
    case 'linkResult':
      return mapLink(s, a.index, (l) => {
        const img: LinkImage = { image: a.image, found: a.found, flags: a.flags, detected: true };
        const at = a.replaces ? l.images.findIndex((x) => x.image.itemId === a.replaces) : -1;
        const images = at >= 0 ? l.images.map((x, k) => (k === at ? img : x)) : [...l.images, img];
        return { ...l, uploading: false, error: null, images };
      });
    case 'linkDetections':
      return mapLink(s, a.index, (l) => ({
        ...l,
        images: l.images.map((x) => (x.image.imageId === a.imageId ? { ...x, found: a.found, flags: a.flags, detected: true } : x)),
      }));
    case 'linkError':
      return mapLink(s, a.index, (l) => ({ ...l, uploading: false, error: a.error }));
    case 'clearLink':
      return mapLink(s, a.index, (l) => ({ ...l, images: l.images.filter((x) => x.image.itemId !== a.itemId), error: null, uploading: false }));
    case 'setNestMode':
      return { ...s, nests: { ...s.nests, mode: a.mode } };
    case 'setNestNames': {
      const names = a.names.filter((n, i) => n && a.names.indexOf(n) === i);
      return {
        ...s,
        nests: {
          ...s.nests,
          names,
          certificate: blankNests(names, s.nests.certificate),
          tracker: blankNests(names, s.nests.tracker),
        },
      };
    }
    case 'setCertificate':
      return { ...s, nests: { ...s.nests, certificate: { ...s.nests.certificate, [a.nest]: a.value } } };
    case 'setCertificateUnit':
      return { ...s, nests: { ...s.nests, certificateUnit: a.unit } };
    case 'setTracker':
      return { ...s, nests: { ...s.nests, tracker: { ...s.nests.tracker, [a.nest]: a.value } } };
    case 'setTrackerAll':
      return {
        ...s,
        nests: {
          ...s.nests,
          tracker: { ...s.nests.tracker, ...a.values },
          trackerUnit: a.unit ?? s.nests.trackerUnit,
        },
      };
    case 'setTrackerUnit':
      return { ...s, nests: { ...s.nests, trackerUnit: a.unit } };
    case 'setTolerance':
      return { ...s, nests: { ...s.nests, toleranceMm: a.value } };
    case 'addStereoImage':
      if (s.nests.stereo.images.some((i) => i.image.imageId === a.image.imageId)) return s;
      return {
        ...s,
        nests: {
          ...s.nests,
          stereo: {
            ...s.nests.stereo,
            images: [...s.nests.stereo.images, { image: a.image, taps: Object.fromEntries(s.nests.names.map((n) => [n, null])) }],
          },
        },
      };
    case 'removeStereoImage':
      return {
        ...s,
        nests: { ...s.nests, stereo: { ...s.nests.stereo, images: s.nests.stereo.images.filter((i) => i.image.imageId !== a.imageId) } },
      };
    case 'setStereoTap':
      return {
        ...s,
        nests: {
          ...s.nests,
          stereo: {
            ...s.nests.stereo,
            images: s.nests.stereo.images.map((i) =>
              i.image.imageId === a.imageId ? { ...i, taps: { ...i.taps, [a.nest]: a.point } } : i),
          },
        },
      };
    case 'setStereoOffset':
      return { ...s, nests: { ...s.nests, stereo: { ...s.nests.stereo, reflectorOffset: a.value } } };
    case 'addCapture': {
      const prev = s.captures[s.captures.length - 1];
      const pose: PoseDraft = prev ? { ...prev.pose, ...(prev.pose.kind === 'reflector_yaw' ? { reflector: [...EMPTY3] as Vec3Text, yaw: '' } : { matrix: '' }) } : defaultPose();
      return { ...s, captures: [...s.captures, { id: localId('cap'), image: null, plate: a.plate, camera: a.camera, pose }] };
    }
    case 'setCapture':
      return { ...s, captures: s.captures.map((c) => (c.id === a.id ? { ...c, ...a.patch } : c)) };
    case 'removeCapture':
      return { ...s, captures: s.captures.filter((c) => c.id !== a.id) };
    case 'setReference':
      return { ...s, evaluation: { ...s.evaluation, reference: a.value, unit: a.unit !== undefined ? a.unit : s.evaluation.unit } };
    case 'convertUnit': {
      // The unit is `to` already; the numbers typed in `from` follow it.
      const c = (v: Vec3Text) => convertVec(v, a.from, a.to);
      if (a.target === 'robot') return { ...s, setup: { ...s.setup, reflectorRcs: c(s.setup.reflectorRcs) } };
      if (a.target === 'certificate') return { ...s, nests: { ...s.nests, certificate: convertVecs(s.nests.certificate, a.from, a.to) } };
      if (a.target === 'tracker') return { ...s, nests: { ...s.nests, tracker: convertVecs(s.nests.tracker, a.from, a.to) } };
      return { ...s, evaluation: { ...s.evaluation, reference: c(s.evaluation.reference) } };
    }
    case 'addShot': {
      const prev = s.evaluation.shots[s.evaluation.shots.length - 1];
      const pose: PoseDraft = prev && prev.pose.kind === 'reflector_yaw'
        ? { ...prev.pose, reflector: [...EMPTY3], yaw: '' } : defaultPose();
      return { ...s, evaluation: { ...s.evaluation, shots: [...s.evaluation.shots, { id: localId('shot'), image: null, pose, point: null }] } };
    }
    case 'setShot':
      return { ...s, evaluation: { ...s.evaluation, shots: s.evaluation.shots.map((x) => (x.id === a.id ? { ...x, ...a.patch } : x)) } };
    case 'removeShot':
      return { ...s, evaluation: { ...s.evaluation, shots: s.evaluation.shots.filter((x) => x.id !== a.id) } };
    case 'job':
      return { ...s, job: a.job };
    case 'result':
      return { ...s, result: a.result };
    case 'notice':
      return { ...s, notice: a.notice };
    default: {
      // Every action is handled above: a new action type without a case fails the type check.
      const unhandled: never = a;
      return unhandled;
    }
  }
}

function mapLink(s: WizardState, index: number, f: (l: LinkDraft) => LinkDraft): WizardState {
  if (index < 0 || index >= s.chain.links.length) return s;
  return { ...s, chain: { links: s.chain.links.map((l, i) => (i === index ? f(l) : l)) } };
}

export function auxCameraKey(s: WizardState): string {
  return s.setup.cameras.find((c) => c.role === 'aux')?.key ?? s.setup.cameras[0]?.key ?? 'aux';
}
export function robotCameraKey(s: WizardState): string {
  return s.setup.cameras.find((c) => c.role === 'robot')?.key ?? s.setup.cameras[s.setup.cameras.length - 1]?.key ?? 'robot';
}
export function observedPlate(s: WizardState): string {
  return s.setup.chainOrder[s.setup.chainOrder.length - 1] ?? s.setup.plates[0]?.name ?? 'P0';
}
export function referencePlate(s: WizardState): string {
  return s.setup.chainOrder[0] ?? 'P0';
}

/** The reducer. A read-only session (a finalised calibration opened from the list) ignores every
 * change of inputs; navigation, job and result updates still apply. */
export function wizardReducer(s: WizardState, a: Action): WizardState {
  if (s.readOnly && INPUT_ACTIONS.has(a.type)) return s;
  return apply(s, a);
}

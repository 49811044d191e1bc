/** From the operator's draft to the service's values (mm, degrees) with per-field problems, and
 * what each step still lacks. Pure functions, unit-tested. */
import { parseMatrix4, isRigid, type Mat4 } from '../lib/pose';
import { idClashes, markerCount, DICTIONARY_SIZES } from '../lib/plates';
import { parseNumber, toDeg, toMm, type LengthUnit } from '../lib/units';
import { unusable, type CameraDraft, type PlateDraft, type PoseDraft, type StepIndex, type Vec3Text, type WizardState } from './wizard';

export type Vec3 = [number, number, number];

export class FieldError extends Error {
  constructor(public field: string, message: string) {
    super(message);
  }
}

export function vec3(text: Vec3Text, unit: LengthUnit, field: string): Vec3 {
  const v = text.map((t) => parseNumber(t));
  const bad = v.findIndex((x) => x === null);
  if (bad >= 0) throw new FieldError(`${field}.${'xyz'[bad]}`, `${'XYZ'[bad]} must be a number`);
  return (v as number[]).map((x) => toMm(x, unit)) as Vec3;
}

export function tryVec3(text: Vec3Text, unit: LengthUnit | ''): Vec3 | null {
  if (!unit) return null;
  try {
    return vec3(text, unit, 'v');
  } catch {
    return null;
  }
}

export function isBlank(text: Vec3Text): boolean {
  return text.every((t) => t.trim() === '');
}

export interface CameraSpec {
  model: 'opencv';
  width: number;
  height: number;
  K: [[number, number, number], [number, number, number], [number, number, number]];
  dist: number[];
  source?: string;
}

export function parseDist(text: string): number[] | null {
  const parts = text.replace(/[[\]]/g, ' ').split(/[\s,;]+/).filter(Boolean);
  const nums = parts.map((p) => parseNumber(p));
  if (nums.some((n) => n === null)) return null;
  return nums as number[];
}

export function cameraSpec(c: CameraDraft): CameraSpec {
  // Messages name the camera: two cameras with an empty width must not read the same twice.
  const cam = `camera ${c.key}`;
  const f = (t: string, field: string, positive = false): number => {
    const v = parseNumber(t);
    if (v === null) throw new FieldError(`cameras.${c.key}.${field}`, `${cam}: ${field} must be a number`);
    if (positive && v <= 0) throw new FieldError(`cameras.${c.key}.${field}`, `${cam}: ${field} must be positive`);
    return v;
  };
  const width = f(c.width, 'width', true);
  const height = f(c.height, 'height', true);
  if (!Number.isInteger(width) || !Number.isInteger(height)) {
    throw new FieldError(`cameras.${c.key}.width`, `${cam}: width and height are whole pixels`);
  }
  const dist = parseDist(c.dist);
  if (dist === null) throw new FieldError(`cameras.${c.key}.dist`, `${cam}: distortion coefficients must be numbers`);
  if (![0, 4, 5, 8, 12, 14].includes(dist.length)) {
    throw new FieldError(`cameras.${c.key}.dist`, `${cam}: ${dist.length} coefficients given; OpenCV accepts 0, 4, 5, 8, 12 or 14`);
  }
  return {
    model: 'opencv',
    width,
    height,
    K: [[f(c.fx, 'fx', true), 0, f(c.cx, 'cx')], [0, f(c.fy, 'fy', true), f(c.cy, 'cy')], [0, 0, 1]],
    dist,
    source: c.source || undefined,
  };
}

export interface PlateSpec {
  kind: 'charuco';
  squares: [number, number];
  square_mm: number;
  marker_mm: number;
  dictionary: string;
  first_marker_id: number;
  legacy_pattern: boolean;
}

export function plateSpec(p: PlateDraft): PlateSpec {
  const n = (t: string, field: string) => {
    const v = parseNumber(t);
    if (v === null) throw new FieldError(`plates.${p.name}.${field}`, `${field} must be a number`);
    return v;
  };
  const sx = n(p.squaresX, 'squaresX');
  const sy = n(p.squaresY, 'squaresY');
  if (!Number.isInteger(sx) || !Number.isInteger(sy) || sx < 2 || sy < 2) {
    throw new FieldError(`plates.${p.name}.squaresX`, 'a ChArUco board needs at least 2 × 2 whole squares');
  }
  const square = n(p.squareMm, 'squareMm');
  const marker = n(p.markerMm, 'markerMm');
  if (square <= 0) throw new FieldError(`plates.${p.name}.squareMm`, 'the square size must be positive');
  if (marker <= 0 || marker >= square) throw new FieldError(`plates.${p.name}.markerMm`, 'the marker must be smaller than the square');
  const first = n(p.firstId, 'firstId');
  if (!Number.isInteger(first) || first < 0) throw new FieldError(`plates.${p.name}.firstId`, 'the first marker id is a whole number ≥ 0');
  const size = DICTIONARY_SIZES[p.dictionary];
  if (size !== undefined && first + markerCount({ squares: [sx, sy] }) > size) {
    throw new FieldError(`plates.${p.name}.firstId`, `ids ${first}..${first + markerCount({ squares: [sx, sy] }) - 1} exceed ${p.dictionary} (${size} markers)`);
  }
  return { kind: 'charuco', squares: [sx, sy], square_mm: square, marker_mm: marker, dictionary: p.dictionary, first_marker_id: first, legacy_pattern: p.legacy };
}

export type RobotPose = { reflector_tcs: Vec3; yaw_deg: number } | { reflector_tcs: Vec3; imu_yaw_deg: number } | { H_tcs_rcs: Mat4 };

export function robotPose(p: PoseDraft, field: string): RobotPose {
  if (p.kind === 'reflector_yaw') {
    const reflector_tcs = vec3(p.reflector, p.unit, `${field}.reflector`);
    const yaw = parseNumber(p.yaw);
    if (yaw === null) throw new FieldError(`${field}.yaw`, 'the heading (yaw) must be a number');
    return p.imu ? { reflector_tcs, imu_yaw_deg: toDeg(yaw, p.angleUnit) } : { reflector_tcs, yaw_deg: toDeg(yaw, p.angleUnit) };
  }
  const H = parseMatrix4(p.matrix);
  if (!H) throw new FieldError(`${field}.matrix`, 'give 16 numbers (or 12: the last row 0 0 0 1 is implied)');
  const Hmm = H.map((r, i) => (i < 3 ? [r[0], r[1], r[2], toMm(r[3], p.unit)] : r));
  if (!isRigid(Hmm, 1e-6)) throw new FieldError(`${field}.matrix`, 'H_tcs_rcs must be rigid: an orthonormal rotation and last row 0 0 0 1');
  return { H_tcs_rcs: Hmm };
}

export function tryPose(p: PoseDraft): RobotPose | null {
  try {
    return robotPose(p, 'pose');
  } catch {
    return null;
  }
}

/** Problems per field for the set-up step. */
export function setupProblems(s: WizardState): FieldError[] {
  const out: FieldError[] = [];
  const attempt = (f: () => void) => {
    try {
      f();
    } catch (e) {
      if (e instanceof FieldError) out.push(e);
      else throw e;
    }
  };
  if (!s.setup.robotId) {
    if (!s.setup.robotName.trim()) out.push(new FieldError('robot.name', 'name the robot'));
    attempt(() => vec3(s.setup.reflectorRcs, s.setup.reflectorUnit, 'robot.reflector'));
  }
  for (const c of s.setup.cameras) attempt(() => cameraSpec(c));
  for (const p of s.setup.plates) attempt(() => plateSpec(p));
  const geo: Record<string, { squares: [number, number]; first_marker_id: number; dictionary: string }> = {};
  for (const p of s.setup.plates) {
    const sx = parseNumber(p.squaresX);
    const sy = parseNumber(p.squaresY);
    const f = parseNumber(p.firstId);
    if (sx !== null && sy !== null && f !== null) geo[p.name] = { squares: [sx, sy], first_marker_id: f, dictionary: p.dictionary };
  }
  for (const [a, b] of idClashes(geo)) {
    out.push(new FieldError(`plates.${b}.firstId`, `marker ids of ${a} and ${b} overlap: plates in one image must not share ids`));
  }
  if (s.setup.chainOrder.length < 1) out.push(new FieldError('plates', 'define at least the reference plate'));
  return out;
}

export interface StepStatus {
  done: boolean;
  missing: string[];
}

export function stepStatus(s: WizardState, step: StepIndex): StepStatus {
  const missing: string[] = [];
  switch (step) {
    case 0:
      for (const p of setupProblems(s)) missing.push(p.message);
      if (!s.sessionId) missing.push('save the set-up to create the session');
      break;
    case 1:
      s.chain.links.forEach((l) => {
        const label = `${l.plates[0]}–${l.plates[1]}`;
        if (!l.images.length) missing.push(`upload the chain image of ${label}`);
        else if (l.images.every(unusable)) missing.push(`retake the chain image of ${label}`);
      });
      break;
    case 2: {
      const names = s.nests.names;
      if (names.length < 3) missing.push('at least three nests');
      if (s.nests.mode === 'certificate') {
        for (const n of names) if (!tryVec3(s.nests.certificate[n] ?? ['', '', ''], s.nests.certificateUnit)) missing.push(`nest ${n} in the reference plate`);
      } else {
        const imgs = s.nests.stereo.images;
        if (imgs.length < 2) missing.push('two or more stereo images');
        for (const n of names) {
          const taps = imgs.filter((i) => i.taps[n]).length;
          if (taps < 2) missing.push(`tap nest ${n} in two or more images`);
        }
      }
      if (!s.nests.trackerUnit) missing.push('choose the unit of the tracker readings');
      for (const n of names) if (!tryVec3(s.nests.tracker[n] ?? ['', '', ''], s.nests.trackerUnit)) missing.push(`tracker reading of nest ${n}`);
      break;
    }
    case 3:
      if (!s.captures.length) missing.push('at least one robot capture');
      s.captures.forEach((c, i) => {
        if (!c.image) missing.push(`image of capture ${i + 1}`);
        if (!tryPose(c.pose)) missing.push(`robot pose of capture ${i + 1}`);
      });
      if (!s.result) missing.push('run the calibration');
      break;
    case 4:
      // Evaluation is optional; when started, it must be complete.
      if (s.evaluation.shots.length) {
        if (!tryVec3(s.evaluation.reference, s.evaluation.unit)) missing.push('the reference point (with its unit)');
        s.evaluation.shots.forEach((x, i) => {
          if (!x.point) missing.push(`tap the reference point in shot ${i + 1}`);
          if (!tryPose(x.pose)) missing.push(`robot pose of shot ${i + 1}`);
        });
      }
      break;
    case 5:
      if (!s.result) missing.push('no result yet');
      break;
  }
  return { done: missing.length === 0, missing };
}

/** Tracker readings in mm, or null with the reason. */
export function trackerMm(s: WizardState): Record<string, Vec3> | null {
  const out: Record<string, Vec3> = {};
  for (const n of s.nests.names) {
    const v = tryVec3(s.nests.tracker[n] ?? ['', '', ''], s.nests.trackerUnit);
    if (!v) return null;
    out[n] = v;
  }
  return out;
}

export function certificateMm(s: WizardState): Record<string, Vec3> | null {
  const out: Record<string, Vec3> = {};
  for (const n of s.nests.names) {
    const v = tryVec3(s.nests.certificate[n] ?? ['', '', ''], s.nests.certificateUnit);
    if (!v) return null;
    out[n] = v;
  }
  return out;
}

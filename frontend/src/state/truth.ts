/** The truth about each step's data: what the operator typed against what the service stores,
 * and the result's named checks. A step is complete (✓) only when the service has what it needs
 * and no check of the latest result that names one of its inputs fails. Pure functions. */
import type { components } from '../api/schema';
import { certificateMm, stepStatus, trackerMm, tryVec3, type StepStatus } from './convert';
import type { StepIndex, WizardState } from './wizard';

type Detail = components['schemas']['SessionDetail'];

export interface Check {
  id: string;
  status: 'pass' | 'warn' | 'fail';
  message: string;
  field?: string | null;
  value?: unknown;
  limit?: unknown;
  unit?: string | null;
}

/** The checks of a result document ([] for results written before checks existed). */
export function resultChecks(result: unknown): Check[] {
  const c = (result as { checks?: unknown } | null)?.checks;
  if (!Array.isArray(c)) return [];
  return c.filter((x): x is Check => !!x && typeof x === 'object' && typeof (x as Check).id === 'string'
    && ['pass', 'warn', 'fail'].includes((x as Check).status));
}

/** Which wizard step an input field belongs to (bundle / API field paths). */
export function stepOfField(field: string | null | undefined): StepIndex | null {
  if (!field) return null;
  const f = field.replace(/^session\./, '');
  if (/^(cameras|robot|plates)\b/.test(f)) return 0;
  if (/^chain\b/.test(f)) return 1;
  if (/^(nests|nests_in_reference_plate|nest_stereo|tracker|registration)\b/.test(f)) return 2;
  if (/^(captures|heading_alignment|robot_pose)\b/.test(f)) return 3;
  if (/^evaluation\b/.test(f)) return 4;
  return null;
}

/** Checks that name an input of the step (the result step shows them all). */
export function checksOfStep(result: unknown, step: StepIndex): Check[] {
  const all = resultChecks(result);
  if (step === 5) return all;
  return all.filter((c) => stepOfField(c.field) === step);
}

/** Checks that name one field or its children (e.g. `captures[1]`). */
export function checksOfField(result: unknown, prefix: string): Check[] {
  return resultChecks(result).filter((c) => c.field === prefix || (c.field ?? '').startsWith(`${prefix}.`) || (c.field ?? '').startsWith(`${prefix}[`));
}

export type SyncState = 'empty' | 'edited' | 'stored';

const close = (a: readonly number[], b: readonly number[], tol = 1e-6) => a.length === b.length && a.every((x, i) => Math.abs(x - b[i]) <= tol * Math.max(1, Math.abs(x)));

/** The newest tracker reading per nest, in mm, as the service stores them. */
export function storedTrackerMm(detail: Detail | null): Record<string, [number, number, number]> {
  const out: Record<string, [number, number, number]> = {};
  for (const r of detail?.object.tracker_nests ?? []) out[r.point_name] = [r.value_mm[0], r.value_mm[1], r.value_mm[2]];
  return out;
}

/** Nests step: not entered, edited here but not stored, or stored on the service (the values on
 * the screen, converted with their unit, are the ones the service holds). */
export function nestsSync(s: WizardState, detail: Detail | null): { state: SyncState; differs: string[] } {
  const n = s.nests;
  const typed = n.names.some((x) => (n.tracker[x] ?? []).some((t) => t.trim() !== ''));
  const stored = storedTrackerMm(detail);
  const differs: string[] = [];
  if (!typed && !Object.keys(stored).length) return { state: 'empty', differs };
  const tr = trackerMm(s);
  for (const name of n.names) {
    const v = tr?.[name] ?? tryVec3(n.tracker[name] ?? ['', '', ''], n.trackerUnit);
    const st = stored[name];
    if (!v || !st || !close(v, st)) differs.push(`tracker reading of nest ${name}`);
  }
  if (n.mode === 'certificate') {
    const cert = certificateMm(s);
    const sc = detail?.object.nests_in_reference_plate ?? null;
    for (const name of n.names) {
      const a = cert?.[name];
      const b = sc?.[name];
      if (!a || !b || !close(a, [b[0], b[1], b[2]])) differs.push(`nest ${name} in the reference plate`);
    }
  } else {
    if (detail?.object.nest_source !== 'stereo') differs.push('the stereo nest measurement');
    if (n.stereo.images.some((i) => !i.image.itemId)) differs.push('stereo images not sent yet');
  }
  return { state: differs.length ? 'edited' : 'stored', differs };
}

/** Server-side completeness items of a step. */
export function serverMissing(detail: Detail | null, step: StepIndex): string[] {
  if (!detail) return [];
  return detail.completeness.missing.filter((m) => stepOfField(m.field) === step).map((m) => m.message);
}

/** The step's status for the stepper and the bottom bar: the local draft's gaps, what the service
 * still lacks for this step, items not stored yet, and failing checks of the latest result. */
export function trueStepStatus(s: WizardState, step: StepIndex, detail: Detail | null): StepStatus & { failing: Check[]; skipped?: boolean } {
  const local = stepStatus(s, step);
  const missing = [...local.missing];
  let skipped = false;
  const add = (m: string) => { if (!missing.includes(m)) missing.push(m); };
  if (s.sessionId && detail) {
    switch (step) {
      case 1:
        if (!detail.object.chain.length) add('upload the chain images');
        break;
      case 2: {
        const sync = nestsSync(s, detail);
        if (sync.state === 'edited') add('save the nests and readings (edited here, not stored)');
        if (sync.state === 'empty') add('enter and save the nests and tracker readings');
        break;
      }
      case 3:
        if (s.captures.some((c) => !c.image?.itemId)) add('add the new capture to the session');
        if (!detail.captures.length) {
          const i = missing.indexOf('run the calibration');
          if (i >= 0) missing.splice(i, 1); // first a capture, then the run
        }
        break;
      case 4: {
        const ev = detail.evaluation;
        // Optional: with no shot stored or typed it is skipped (neither ✓ nor missing).
        if (!ev?.shots.length && !s.evaluation.shots.length) skipped = true;
        else if (!ev?.shots.length) add('add the evaluation shots to the session');
        else if (!ev.reference_point_tcs) add('the reference point');
        if (s.evaluation.shots.some((x) => !x.itemId && !x.image?.itemId)) add('add the new shot to the session');
        break;
      }
      case 5:
        if (detail.stale_inputs?.length) add(`run again: the result was computed from other inputs (${detail.stale_inputs[0]})`);
        break;
      default:
        break;
    }
    for (const m of serverMissing(detail, step)) add(m);
  }
  const failing = checksOfStep(s.result, step).filter((c) => c.status === 'fail');
  for (const c of failing) add(`check ${c.id} fails: ${c.message}`);
  // A skipped optional step is not done (no ✓) and lacks nothing.
  return { done: missing.length === 0 && !skipped, missing, failing, ...(skipped && !missing.length ? { skipped } : {}) };
}

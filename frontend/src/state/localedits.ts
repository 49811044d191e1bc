/** What this tablet's draft shows in place of the stored values: after a reload the wizard shows
 * the local draft (typed but not sent), so it says which parts differ from the service's and
 * offers to discard them. Pure functions of two wizard states. */
import { isLengthUnit, parseNumber, toMm } from '../lib/units';
import type { Vec3Text, WizardState } from './wizard';

const filled = (v: Vec3Text) => v.some((x) => x.trim() !== '');

/** v (in `unit`) and w (in `wUnit`) are the same point within 1e-9 mm (both empty counts as same). */
function sameVec(v: Vec3Text, unit: string, w: Vec3Text, wUnit: string): boolean {
  if (!filled(v) && !filled(w)) return true;
  return v.every((x, i) => {
    const a = parseNumber(x);
    const b = parseNumber(w[i]);
    if (a === null || b === null) return x.trim() === w[i].trim();
    const am = isLengthUnit(unit) ? toMm(a, unit) : a;
    const bm = isLengthUnit(wUnit) ? toMm(b, wUnit) : b;
    return Math.abs(am - bm) < 1e-9;
  });
}

/** The parts of `shown` that are this tablet's edits, not what `stored` (the service's view)
 * holds, in words (empty: the page shows what is stored). */
export function localEdits(stored: WizardState, shown: WizardState): string[] {
  const out: string[] = [];
  if (shown.name !== stored.name) out.push('the session name');
  const sn = stored.nests;
  const dn = shown.nests;
  const certs = dn.names.filter((n) => !sameVec(dn.certificate[n] ?? ['', '', ''], dn.certificateUnit, sn.certificate[n] ?? ['', '', ''], sn.certificateUnit));
  if (certs.length) out.push(`nest certificate values (${certs.join(', ')})`);
  const tr = dn.names.filter((n) => !sameVec(dn.tracker[n] ?? ['', '', ''], dn.trackerUnit, sn.tracker[n] ?? ['', '', ''], sn.trackerUnit));
  if (tr.length) out.push(`tracker readings of nests ${tr.join(', ')}`);
  if (dn.names.join('\u0000') !== sn.names.join('\u0000') && !certs.length && !tr.length) out.push('the nest names');
  if ((dn.stereo.reflectorOffset || '') !== (sn.stereo.reflectorOffset || '') && parseNumber(dn.stereo.reflectorOffset) !== parseNumber(sn.stereo.reflectorOffset)) out.push('the stereo reflector offset');
  const ev = shown.evaluation;
  if (!sameVec(ev.reference, ev.unit, stored.evaluation.reference, stored.evaluation.unit)) out.push('the evaluation reference point');
  const nCap = shown.captures.length - stored.captures.length;
  if (nCap > 0) out.push(nCap === 1 ? '1 capture not sent' : `${nCap} captures not sent`);
  const nShot = ev.shots.length - stored.evaluation.shots.length;
  if (nShot > 0) out.push(nShot === 1 ? '1 evaluation shot not sent' : `${nShot} evaluation shots not sent`);
  return out;
}

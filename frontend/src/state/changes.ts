/** What changed on the service between two reads of a session (another tablet or client edited
 * it), in words for the operator; and whether a refusal means the tablet's view was stale. Pure. */
import { ApiError } from '../api/client';
import type { components } from '../api/schema';
import { baseName } from './hydrate';

type Detail = components['schemas']['SessionDetail'];

/** The service refused an edit because the item is no longer what this tablet showed (409 naming
 * the expected id or the replaced image). */
export function isStale(e: unknown): e is ApiError {
  return e instanceof ApiError && e.status === 409 && (e.field === 'expected_id' || e.field === 'replaces');
}

interface Item {
  id: number;
  label: string;
  sig: string;
}

function diff(what: string, before: Item[], after: Item[]): string[] {
  const out: string[] = [];
  const a = new Map(after.map((x) => [x.id, x]));
  const b = new Map(before.map((x) => [x.id, x]));
  const removed = before.filter((x) => !a.has(x.id)).map((x) => x.label);
  const added = after.filter((x) => !b.has(x.id)).map((x) => x.label);
  const edited = after.filter((x) => b.has(x.id) && b.get(x.id)!.sig !== x.sig).map((x) => x.label);
  if (removed.length) out.push(`${what} removed: ${removed.join(', ')}`);
  if (added.length) out.push(`${what} added: ${added.join(', ')}`);
  if (edited.length) out.push(`${what} changed: ${edited.join(', ')}`);
  return out;
}

const sig = (o: unknown) => JSON.stringify(o);

/** The differences of the stored inputs, e.g. ["capture removed: 01.png"]. */
export function describeChanges(before: Detail | null, after: Detail | null): string[] {
  if (!before || !after) return [];
  const out: string[] = [];
  out.push(...diff('chain image',
    before.object.chain.map((c) => ({ id: c.id, label: baseName(c.filename), sig: '' })),
    after.object.chain.map((c) => ({ id: c.id, label: baseName(c.filename), sig: '' }))));
  out.push(...diff('capture',
    before.captures.map((c) => ({ id: c.id, label: baseName(c.filename), sig: sig(c.robot_pose) })),
    after.captures.map((c) => ({ id: c.id, label: baseName(c.filename), sig: sig(c.robot_pose) }))));
  const shots = (d: Detail) => (d.evaluation?.shots ?? []).map((s) => ({
    id: s.id, label: s.filename ? baseName(s.filename) : `shot ${s.index + 1}`, sig: sig([s.point_px, s.robot_pose]),
  }));
  out.push(...diff('evaluation shot', shots(before), shots(after)));
  const newest = (d: Detail) => {
    const m = new Map<string, number>();
    for (const r of d.object.tracker_nests) m.set(r.point_name, r.id);
    return [...m].map(([name, id]) => ({ id, label: `nest ${name}`, sig: '' }));
  };
  const nb = newest(before);
  const na = newest(after);
  const again = na.filter((x) => nb.some((y) => y.label === x.label && y.id !== x.id)).map((x) => x.label);
  if (again.length) out.push(`tracker reading entered again: ${again.join(', ')}`);
  const gone = nb.filter((x) => !na.some((y) => y.label === x.label)).map((x) => x.label);
  if (gone.length) out.push(`tracker reading removed: ${gone.join(', ')}`);
  return out;
}

/** The notice shown after a stale edit was refused and the session re-read. */
export function staleNotice(action: string, changes: string[]): string {
  const what = changes.length ? ` Changed since: ${changes.join('; ')}.` : '';
  return `Not done: ${action}. The session was changed on another tablet or by another client, so the list `
    + `was reloaded from the service.${what} Check the list and try again.`;
}

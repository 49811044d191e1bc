/** Drafts in localStorage, one per session (and one for a session not yet created), so that form
 * entries survive a reload or a dropped tablet connection. */
import { initialState, type LinkDraft, type LinkImage, type WizardState } from './wizard';

const PREFIX = 'chaincal.draft.';
export const NEW_KEY = 'new';

export function draftKey(sessionId: string | null): string {
  return PREFIX + (sessionId ?? NEW_KEY);
}

export function saveDraft(s: WizardState, storage: Storage = localStorage): void {
  try {
    // Transient parts (upload in progress, notices) are not kept.
    const keep: WizardState = {
      ...s,
      notice: null,
      chain: { links: s.chain.links.map((l) => ({ ...l, uploading: false })) },
    };
    storage.setItem(draftKey(s.sessionId), JSON.stringify(keep));
  } catch {
    /* storage full or disabled: the server state still holds what was sent */
  }
}

/** A link as stored by this tablet, also by an older wizard that kept one image per link. */
function linkOfDraft(l: LinkDraft): LinkDraft {
  if (Array.isArray(l.images)) return l;
  const old = l as unknown as { image?: LinkImage['image'] | null; found?: LinkImage['found']; flags?: LinkImage['flags']; detected?: boolean };
  return { plates: l.plates, camera: l.camera, images: old.image ? [{ image: old.image, found: old.found ?? [], flags: old.flags ?? [], detected: old.detected }] : [] };
}

export function loadDraft(sessionId: string | null, storage: Storage = localStorage): WizardState | null {
  try {
    const raw = storage.getItem(draftKey(sessionId));
    if (!raw) return null;
    const d = JSON.parse(raw) as Partial<WizardState>;
    if (d.version !== 1) return null;
    const base = initialState();
    return {
      ...base,
      ...d,
      setup: { ...base.setup, ...d.setup },
      chain: { links: (d.chain?.links ?? base.chain.links).map(linkOfDraft) },
      nests: { ...base.nests, ...d.nests, stereo: { ...base.nests.stereo, ...d.nests?.stereo } },
      evaluation: { ...base.evaluation, ...d.evaluation },
      notice: null,
    } as WizardState;
  } catch {
    return null;
  }
}

export function clearDraft(sessionId: string | null, storage: Storage = localStorage): void {
  try {
    storage.removeItem(draftKey(sessionId));
  } catch {
    /* ignore */
  }
}

/** After the session has been created, the "new" draft moves to the session's key. */
export function adoptNewDraft(sessionId: string, storage: Storage = localStorage): void {
  const d = loadDraft(null, storage);
  if (d) {
    saveDraft({ ...d, sessionId }, storage);
    clearDraft(null, storage);
  }
}

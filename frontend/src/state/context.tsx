/** The wizard's controller: the reducer, its draft in localStorage, and the server's view of the
 * session (re-read after every change the service makes). */
import { createContext, useCallback, useContext, useEffect, useReducer, useRef, useState, type Dispatch, type ReactNode } from 'react';
import { api, type SessionDetail } from '../api/service';
import { messageOf } from '../api/client';
import { describeChanges, isStale, staleNotice } from './changes';
import { clearDraft, loadDraft, saveDraft } from './draft';
import { fromServer, mergeDraft, sessionReducer, type SessionAction } from './hydrate';
import { localEdits } from './localedits';
import { initialState, type StepIndex, type WizardState } from './wizard';
import { usePermissions } from './roles';

export interface WizardCtx {
  state: WizardState;
  dispatch: Dispatch<SessionAction>;
  detail: SessionDetail | null;
  /** Re-read the session from the service and merge it into the state. */
  refresh: () => Promise<SessionDetail | null>;
  loading: boolean;
  loadError: string | null;
  /** When `e` says the tablet's view was stale (409 from the service), re-read the session and
   * show what changed; true then (the caller stops), false for any other error. */
  onStale: (e: unknown, action: string) => Promise<boolean>;
  /** After a reload that showed this tablet's draft: what the page shows in place of the stored
   * values (empty when it shows what is stored). */
  localEdits: string[];
  /** Drop the draft: show the service's values. */
  discardEdits: () => void;
}

const Ctx = createContext<WizardCtx | null>(null);

export function useWizard(): WizardCtx {
  const c = useContext(Ctx);
  if (!c) throw new Error('useWizard outside WizardProvider');
  return c;
}

export function WizardProvider(props: { sessionId: string | null; step: StepIndex; view: boolean; children: ReactNode }) {
  const { sessionId, step, view } = props;
  // A role that may not edit (a reviewer) sees every input read-only.
  const noEdit = !usePermissions().edit;
  const [state, dispatch] = useReducer(sessionReducer, null, () => {
    const d = loadDraft(sessionId);
    return d ? { ...d, step, readOnly: d.readOnly || noEdit } : { ...initialState(), sessionId, step, readOnly: noEdit };
  });
  const [detail, setDetail] = useState<SessionDetail | null>(null);
  const [loading, setLoading] = useState(!!sessionId);
  const [loadError, setLoadError] = useState<string | null>(null);
  /** The service's view of the session (as wizard state) and its result, as last read. */
  const [stored, setStored] = useState<{ server: WizardState; result: unknown } | null>(null);
  /** The first read found a draft that differs from what is stored. */
  const [draftShown, setDraftShown] = useState(false);
  const firstRead = useRef(true);

  const refresh = useCallback(async () => {
    if (!sessionId) return null;
    try {
      const d = await api.getSession(sessionId);
      setDetail(d);
      const server = fromServer(d);
      let result: unknown = null;
      if (d.latest_result_id !== null && d.latest_result_id !== undefined) {
        try {
          result = await api.result(sessionId);
        } catch {
          result = null;
        }
      }
      const draft = loadDraft(sessionId);
      if (firstRead.current) {
        firstRead.current = false;
        if (draft && !view && !noEdit && localEdits(server, mergeDraft(server, draft)).length) setDraftShown(true);
      }
      setStored({ server, result });
      dispatch({ type: 'server', server, fallbackDraft: draft, readOnly: server.readOnly || view || noEdit, result });
      setLoadError(null);
      return d;
    } catch (e) {
      setLoadError(messageOf(e));
      return null;
    } finally {
      setLoading(false);
    }
  }, [sessionId, view, noEdit]);

  useEffect(() => {
    void refresh();
  }, [refresh]);

  const onStale = useCallback(async (e: unknown, action: string) => {
    if (!isStale(e)) return false;
    const after = await refresh();
    dispatch({ type: 'notice', notice: { kind: 'error', text: staleNotice(action, describeChanges(detail, after)) } });
    return true;
  }, [refresh, detail]);

  const edits = draftShown && stored ? localEdits(stored.server, state) : [];
  const discardEdits = useCallback(() => {
    if (!stored) return;
    clearDraft(sessionId);
    setDraftShown(false);
    dispatch({ type: 'discard', server: stored.server, readOnly: stored.server.readOnly || view || noEdit, result: stored.result });
  }, [stored, sessionId, view, noEdit]);

  useEffect(() => {
    if (state.step !== step) dispatch({ type: 'goto', step });
    // eslint-disable-next-line react-hooks/exhaustive-deps
  }, [step]);

  useEffect(() => {
    if (!view && !noEdit) saveDraft(state);
  }, [state, view, noEdit]);

  return <Ctx.Provider value={{ state, dispatch, detail, refresh, loading, loadError, onStale, localEdits: edits, discardEdits }}>{props.children}</Ctx.Provider>;
}

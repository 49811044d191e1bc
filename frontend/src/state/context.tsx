/** The wizard's controller: the reducer, its draft in localStorage, and the server's view of the
 * session (re-read after every change the service makes). */
import { createContext, useCallback, useContext, useEffect, useReducer, useState, type Dispatch, type ReactNode } from 'react';
import { api, type SessionDetail } from '../api/service';
import { ApiError } from '../api/client';
import { describeChanges, isStale, staleNotice } from './changes';
import { loadDraft, saveDraft } from './draft';
import { fromServer, sessionReducer, type SessionAction } from './hydrate';
import { initialState, type StepIndex, type WizardState } from './wizard';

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
}

const Ctx = createContext<WizardCtx | null>(null);

export function useWizard(): WizardCtx {
  const c = useContext(Ctx);
  if (!c) throw new Error('useWizard outside WizardProvider');
  return c;
}

export function WizardProvider(props: { sessionId: string | null; step: StepIndex; view: boolean; children: ReactNode }) {
  const { sessionId, step, view } = props;
  const [state, dispatch] = useReducer(sessionReducer, null, () => {
    const d = loadDraft(sessionId);
    return d ? { ...d, step } : { ...initialState(), sessionId, step };
  });
  const [detail, setDetail] = useState<SessionDetail | null>(null);
  const [loading, setLoading] = useState(!!sessionId);
  const [loadError, setLoadError] = useState<string | null>(null);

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
      dispatch({ type: 'server', server, fallbackDraft: loadDraft(sessionId), readOnly: server.readOnly || view, result });
      setLoadError(null);
      return d;
    } catch (e) {
      setLoadError(e instanceof ApiError ? e.message : String(e));
      return null;
    } finally {
      setLoading(false);
    }
  }, [sessionId, view]);

  useEffect(() => {
    void refresh();
  }, [refresh]);

  const onStale = useCallback(async (e: unknown, action: string) => {
    if (!isStale(e)) return false;
    const after = await refresh();
    dispatch({ type: 'notice', notice: { kind: 'error', text: staleNotice(action, describeChanges(detail, after)) } });
    return true;
  }, [refresh, detail]);

  useEffect(() => {
    if (state.step !== step) dispatch({ type: 'goto', step });
    // eslint-disable-next-line react-hooks/exhaustive-deps
  }, [step]);

  useEffect(() => {
    if (!view) saveDraft(state);
  }, [state, view]);

  return <Ctx.Provider value={{ state, dispatch, detail, refresh, loading, loadError, onStale }}>{props.children}</Ctx.Provider>;
}

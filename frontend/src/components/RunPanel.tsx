/** Run the pipeline on the session: POST /run, then follow the job's server-sent events
 * (/api/jobs/{id}/events; polling GET /api/jobs/{id} if the stream drops) with a progress bar,
 * and fetch the result when the job has succeeded. */
import { useCallback, useEffect, useRef, useState } from 'react';
import { messageOf } from '../api/client';
import { api, jobEventsUrl } from '../api/service';
import { useWizard } from '../state/context';
import { jobErrorText } from '../state/hydrate';
import type { JobState } from '../state/wizard';
import { ProgressBar } from './charts';
import { Msg } from './ui';

/** A job's error as one line (the same text as the session's stored jobs show). */
const jobError = jobErrorText;

export function parseJobEvent(data: string): Partial<JobState> | null {
  try {
    const o = JSON.parse(data) as Record<string, unknown>;
    const out: Partial<JobState> = {};
    if (typeof o.state === 'string') out.state = o.state as JobState['state'];
    if (typeof o.progress === 'number') out.progress = o.progress;
    if (typeof o.message === 'string') out.message = o.message;
    if (o.error) out.error = jobError(o.error);
    return out;
  } catch {
    return null;
  }
}

export function useJobFollower() {
  const { state, dispatch, refresh } = useWizard();
  const esRef = useRef<EventSource | null>(null);
  const pollRef = useRef<number | null>(null);
  const jobRef = useRef<JobState | null>(state.job);
  jobRef.current = state.job;

  const stop = useCallback(() => {
    esRef.current?.close();
    esRef.current = null;
    if (pollRef.current !== null) window.clearInterval(pollRef.current);
    pollRef.current = null;
  }, []);

  const finish = useCallback(async (job: JobState) => {
    stop();
    dispatch({ type: 'job', job });
    if (job.state === 'succeeded' && state.sessionId) {
      try {
        const r = await api.result(state.sessionId);
        dispatch({ type: 'result', result: r });
      } catch (e) {
        dispatch({ type: 'notice', notice: { kind: 'error', text: messageOf(e) } });
      }
      void refresh();
    }
  }, [dispatch, refresh, state.sessionId, stop]);

  const follow = useCallback((jobId: string) => {
    stop();
    const update = (patch: Partial<JobState>) => {
      const cur = jobRef.current && jobRef.current.id === jobId ? jobRef.current : { id: jobId, state: 'queued' as const, progress: 0 };
      const next = { ...cur, ...patch };
      jobRef.current = next;
      if (next.state === 'succeeded' || next.state === 'failed') void finish(next);
      else dispatch({ type: 'job', job: next });
    };
    const poll = () => {
      if (pollRef.current !== null) return;
      pollRef.current = window.setInterval(async () => {
        try {
          const j = await api.job(jobId);
          update({ state: j.state, progress: j.progress, message: j.message, error: jobError(j.error) });
        } catch {
          /* keep polling */
        }
      }, 1000);
    };
    if (typeof EventSource !== 'undefined') {
      const es = new EventSource(jobEventsUrl(jobId));
      esRef.current = es;
      const on = (ev: MessageEvent) => {
        const p = parseJobEvent(ev.data);
        if (p) update(p);
      };
      es.onmessage = on;
      for (const name of ['progress', 'state', 'job', 'done', 'end', 'succeeded', 'failed']) es.addEventListener(name, on as EventListener);
      es.onerror = () => {
        // The stream ended or dropped: fall back to polling until the job is over.
        es.close();
        if (esRef.current === es) esRef.current = null;
        const j = jobRef.current;
        if (!j || (j.state !== 'succeeded' && j.state !== 'failed')) poll();
      };
    } else poll();
  }, [dispatch, finish, stop]);

  useEffect(() => stop, [stop]);
  // Resume following a job that was running when the page was reloaded.
  useEffect(() => {
    const j = state.job;
    if (j && (j.state === 'queued' || j.state === 'running') && !esRef.current && pollRef.current === null) follow(j.id);
  }, [state.job, follow]);

  return { follow };
}

export function RunPanel(props: { label?: string; disabled?: boolean; testid?: string }) {
  const { state, dispatch, detail } = useWizard();
  // What the service still needs: it would refuse the run (409), so Run is off and says why.
  const blocked = detail?.completeness && !detail.completeness.complete ? detail.completeness.missing.map((m) => m.message) : [];
  const { follow } = useJobFollower();
  const [error, setError] = useState<string | null>(null);
  // Set synchronously on the first tap: a second tap before the answer does nothing (the service
  // also answers a second request with the pending job).
  const starting = useRef(false);
  const [sending, setSending] = useState(false);
  const job = state.job;
  const running = job && (job.state === 'queued' || job.state === 'running');
  const tid = props.testid ?? 'run';
  const failRef = useRef<HTMLDivElement | null>(null);
  const failed = job?.state === 'failed';
  useEffect(() => {
    // The failure message must not hide under the sticky bottom bar.
    if (failed) failRef.current?.scrollIntoView({ block: 'center', behavior: 'auto' });
  }, [failed, job?.id]);
  const run = async () => {
    if (starting.current) return;
    starting.current = true;
    setSending(true);
    setError(null);
    try {
      const j = await api.run(state.sessionId!);
      const js: JobState = { id: String(j.job_id), state: j.state, progress: 0, message: j.created === false ? `${j.state} (already requested)` : 'queued' };
      dispatch({ type: 'job', job: js });
      follow(js.id);
    } catch (e) {
      setError(messageOf(e));
    } finally {
      starting.current = false;
      setSending(false);
    }
  };
  return (
    <div data-testid={`${tid}-panel`}>
      <div className="row" style={{ alignItems: 'center' }}>
        <button type="button" className="btn primary" data-testid={`${tid}-button`} disabled={props.disabled || blocked.length > 0 || !!running || sending || state.readOnly} onClick={run}>
          {running || sending ? 'Running…' : props.label ?? 'Run the calibration'}
        </button>
        {job && <span className="hint" data-testid={`${tid}-job-state`}>job {job.id}: {job.state}</span>}
      </div>
      {blocked.length > 0 && !props.disabled && !state.readOnly && (
        <p className="hint" data-testid={`${tid}-blocked`}>Run is off until this is fixed: {blocked.join('; ')}.</p>
      )}
      {running && <div style={{ marginTop: '0.5rem' }}><ProgressBar value={job!.progress} label={job!.message || job!.state} testid={`${tid}-progress`} /></div>}
      {failed && <div ref={failRef}><Msg kind="error" testid={`${tid}-failed`}>The run failed: {job.error ?? job.message}</Msg></div>}
      {error && <Msg kind="error" testid={`${tid}-error`}>{error}</Msg>}
    </div>
  );
}

/** Step 5: summary, the joint adjustment (sigma, budget, outliers), the embedded 3D view,
 * warnings, downloads (result JSON, session bundle zip), the audit trail; finalise. */
import { useEffect, useState } from 'react';
import { ApiError, messageOf } from '../api/client';
import { api, bundleUrl, resultUrl } from '../api/service';
import { ChainGraph } from '../components/charts';
import { PoseView } from '../components/PoseView';
import { RunPanel } from '../components/RunPanel';
import { Badge, Card, Msg } from '../components/ui';
import { ChecksList, ConfirmDialog, RevisionAction } from '../components/truth';
import { resultChecks, type Check } from '../state/truth';
import type { Mat4 } from '../lib/pose';
import { fmt } from '../lib/units';
import { useWizard } from '../state/context';
import { roleBlock, usePermissions } from '../state/roles';
import { robotCameraKey } from '../state/wizard';
import { EvaluationTable } from './EvaluationStep';
import { AdjustmentBlock } from '../results/Adjustment';
import { AuditTrail } from '../results/AuditTrail';
import { Viewer3D } from '../results/Viewer3D';
import type { Adjusted } from '../results/api';

interface ResultDoc {
  name?: string;
  H_ccs_rcs: Mat4;
  H_rcs_ccs?: Mat4;
  calibration_object?: {
    path?: string[];
    n_links?: number;
    links?: { index: number; plates: [string, string]; corners?: Record<string, number>; rms_px?: Record<string, number> }[];
    registration?: { rms_mm?: number; max_mm?: number; tolerance_mm?: number; residual_norms_mm?: Record<string, number> };
  };
  captures?: { index: number; image?: string; corners?: number; rms_px?: number }[];
  capture_spread?: { n?: number; rms_translation_mm?: number; rms_rotation_deg?: number } | null;
  warnings?: string[];
  software?: { name?: string; version?: string };
  inputs?: { session_json_sha256?: string };
  adjusted?: Adjusted | null;
}

export function ResultStep() {
  const { state, detail, refresh } = useWizard();
  const perms = usePermissions();
  const r = state.result as ResultDoc | null;
  const id = state.sessionId!;
  const [downloads, setDownloads] = useState<{ name: string; filename: string; url: string; kind: string }[]>([]);
  const [unavailable, setUnavailable] = useState<string[]>([]);
  const resultId = detail?.latest_result_id ?? null;
  useEffect(() => {
    if (resultId === null) return;
    api.downloads(id).then((d) => {
      setDownloads(d.downloads);
      setUnavailable((d.unavailable ?? []).map((u) => String(u.reason ?? u.message ?? u.name ?? JSON.stringify(u))));
    }).catch(() => setDownloads([]));
  }, [id, resultId]);
  if (!r) {
    return (
      <Card title="No result yet">
        <p>Run the calibration in step 3 first.</p>
        <RunPanel testid="result-run" />
      </Card>
    );
  }
  const reg = r.calibration_object?.registration;
  const finalised = detail?.finalised ?? null;
  const stale = detail?.stale_inputs ?? [];
  const path = r.calibration_object?.path ?? state.setup.chainOrder;
  return (
    <div>
      {stale.length > 0 && (
        <Card title="This result is out of date" testid="result-stale-card">
          <Msg kind="warn" testid="result-stale">
            The result was computed from other inputs than the session has now: {stale.join('; ')}. Run the calibration again
            before finalising.
          </Msg>
          <RunPanel testid="stale-run" label="Run again" />
        </Card>
      )}
      {finalised && <RevisionAction sessionId={id} step={5} testid="result-new-revision" />}
      <Card title="Summary" testid="result-summary">
        <dl className="kv">
          <dt>Session</dt><dd data-testid="result-session">{id}{state.name ? ` — ${state.name}` : ''}{r.name && r.name !== state.name ? ` (result of “${r.name}”)` : ''}</dd>
          <dt>Robot</dt><dd>{state.setup.robotName || detail?.robot.name || '—'}</dd>
          <dt>State</dt><dd>{detail?.state ?? '—'} {finalised && <Badge kind="ok" testid="finalised-badge">finalised {new Date(finalised.finalised_at).toLocaleString()}</Badge>}</dd>
          <dt>Chain</dt><dd>{path.join(' → ')} ({r.calibration_object?.n_links ?? path.length - 1} links)</dd>
          <dt>Registration</dt>
          <dd data-testid="result-registration">
            RMS {fmt(reg?.rms_mm, 3)} mm, max {fmt(reg?.max_mm, 3)} mm{' '}
            {reg?.max_mm !== undefined && <Badge kind={reg.max_mm <= (reg.tolerance_mm ?? 0.5) ? 'ok' : 'bad'}>{reg.max_mm <= (reg.tolerance_mm ?? 0.5) ? 'pass' : 'fail'} (tolerance {fmt(reg.tolerance_mm ?? 0.5, 2)} mm)</Badge>}
          </dd>
          <dt>Captures</dt>
          <dd>
            {r.captures?.length ?? 0}
            {r.capture_spread && ` — spread: RMS ${fmt(r.capture_spread.rms_translation_mm, 2)} mm, ${fmt(r.capture_spread.rms_rotation_deg, 3)}°`}
          </dd>
          <dt>Software</dt><dd>{r.software?.name} {r.software?.version}</dd>
        </dl>
        <ChainGraph
          order={path}
          testid="result-chain"
          camera={robotCameraKey(state)}
          links={(r.calibration_object?.links ?? []).map((l) => ({
            plates: l.plates,
            status: 'ok',
            label: l.rms_px ? Object.values(l.rms_px).map((x) => `${fmt(x, 2)} px`).join(' / ') : `image ${l.index + 1}`,
          }))}
        />
      </Card>

      <Card title="H_ccs_rcs" testid="result-pose-card">
        <PoseView H={r.H_ccs_rcs} testid="result-pose" />
      </Card>

      <Card title="Joint adjustment" testid="result-adjusted-card">
        <AdjustmentBlock adjusted={r.adjusted} sequentialH={r.H_ccs_rcs} checks={resultChecks(r)} testid="adjusted" />
      </Card>

      <Card title="3D view" testid="result-3d">
        <Viewer3D sessionId={id} resultId={resultId} testid="viewer" />
      </Card>

      <Card title="Checks" testid="result-checks-card">
        {resultChecks(r).length ? (
          <ChecksList checks={resultChecks(r)} testid="result-checks" />
        ) : <p className="muted" data-testid="result-no-checks">This result carries no named checks (computed before they existed).</p>}
      </Card>

      <Card title="Warnings" testid="result-warnings">
        {(r.warnings ?? []).length ? (r.warnings ?? []).map((w, i) => <Msg key={i} kind="warn" testid={`warning-${i}`}>{w}</Msg>) : <Msg kind="ok" testid="no-warnings">No warnings.</Msg>}
      </Card>

      {r && (r as { evaluation?: unknown }).evaluation ? (
        <Card title="Evaluation" testid="result-evaluation">
          <EvaluationTable result={r} testid="result-eval-table" />
        </Card>
      ) : null}

      <Card title="Downloads" testid="downloads">
        <div className="row">
          <a className="btn primary" href={resultUrl(id)} download={`chaincal-result-session-${id}.json`} data-testid="download-result">Result JSON</a>
          <a className="btn" href={bundleUrl(id)} download data-testid="download-bundle">Session bundle (zip)</a>
        </div>
        {downloads.length > 0 && (
          <ul className="downloads" data-testid="download-list">
            {downloads.map((d) => (
              <li key={d.kind}><a className="btn small" href={d.url} download={d.filename}>{d.name}</a> <span className="hint">{d.filename}</span></li>
            ))}
          </ul>
        )}
        {unavailable.length > 0 && <p className="hint">Not available for this result: {unavailable.join('; ')}</p>}
        <div className="row" style={{ marginTop: '0.5rem' }}>
          <a className="btn" href={`/api/sessions/${encodeURIComponent(id)}/viewer/`} target="_blank" rel="noreferrer" data-testid="open-viewer">3D view of the set-up</a>
        </div>
        <p className="hint">The bundle re-imports to the same result (POST /api/bundles, or <code>chaincal run</code> on the unzipped folder).</p>
      </Card>

      <Card title="Audit trail" testid="result-audit">
        <AuditTrail sessionId={id} refreshKey={`${resultId}-${finalised?.finalised_at ?? ''}`} testid="audit" />
      </Card>

      {!finalised && (!state.readOnly || !perms.edit) && <FinaliseCard sessionId={id} checks={resultChecks(r)} stale={stale} onDone={refresh} />}
    </div>
  );
}

/** 409 of POST /finalise because of failing checks: the checks it lists (or none). */
function failingFrom(e: unknown): Check[] | null {
  if (!(e instanceof ApiError) || e.status !== 409) return null;
  const b = e.body as { detail?: { checks?: unknown; failing?: unknown } } | null;
  const list = (b?.detail?.checks ?? b?.detail?.failing) as unknown;
  if (Array.isArray(list)) return resultChecks({ checks: list }).filter((c) => c.status === 'fail');
  return /check/i.test(e.message) && /override_reason|reason/i.test(e.message) ? [] : null;
}

/** Finalise with a confirmation tap; with failing checks, a non-empty reason is asked for and sent
 * as override_reason (the service refuses with 409 otherwise). */
function FinaliseCard(props: { sessionId: string; checks: Check[]; stale: string[]; onDone: () => Promise<unknown> }) {
  const [open, setOpen] = useState(false);
  const [reason, setReason] = useState('');
  const [failing, setFailing] = useState<Check[]>(() => props.checks.filter((c) => c.status === 'fail'));
  const [needReason, setNeedReason] = useState(failing.length > 0);
  const [error, setError] = useState<string | null>(null);
  const [busy, setBusy] = useState(false);
  const roleOff = roleBlock(usePermissions(), 'signOff');
  useEffect(() => {
    const f = props.checks.filter((c) => c.status === 'fail');
    setFailing(f);
    setNeedReason(f.length > 0);
  }, [props.checks]);
  const send = async () => {
    setBusy(true);
    setError(null);
    try {
      await api.finalise(props.sessionId, needReason ? { override_reason: reason.trim() } as Record<string, unknown> : {});
      setOpen(false);
      await props.onDone();
    } catch (e) {
      const f = failingFrom(e);
      if (f !== null) {
        if (f.length) setFailing(f);
        setNeedReason(true);
        setError(reason.trim() ? (e as ApiError).message : null);
      } else {
        setOpen(false);
        setError(messageOf(e));
        // A result of other inputs: re-read the session, which then offers to run again.
        if (e instanceof ApiError && e.status === 409 && e.field === 'result_id') await props.onDone();
      }
    } finally {
      setBusy(false);
    }
  };
  return (
    <Card title="Accept the calibration" testid="finalise-card">
      <p className="hint">Finalising makes the session and its calibration object immutable; later edits create a new revision.</p>
      {!open && error && <Msg kind="error" testid="finalise-error">{error}</Msg>}
      {props.stale.length > 0 && <p className="hint" data-testid="finalise-stale">Finalise is off: the result is out of date (run again first).</p>}
      {roleOff && <p className="hint" data-testid="finalise-role">Finalise is off: {roleOff}.</p>}
      <button type="button" className="btn" data-testid="finalise" disabled={props.stale.length > 0 || !!roleOff} title={roleOff ? `Finalise is off: ${roleOff}` : undefined} onClick={() => { setError(null); setOpen(true); }}>Finalise…</button>
      {open && (
        <ConfirmDialog
          title={needReason ? 'Finalise despite failing checks?' : 'Finalise this calibration?'}
          confirm={busy ? 'Finalising…' : needReason ? 'Finalise with this reason' : 'Finalise'}
          confirmDisabled={busy || (needReason && !reason.trim())}
          onConfirm={() => void send()}
          onCancel={() => { setOpen(false); setError(null); }}
          testid="finalise-dialog"
        >
          <p>Session {props.sessionId} and its calibration object become read-only, and the latest result becomes the accepted calibration.</p>
          {needReason && (
            <>
              {failing.length > 0 ? <ChecksList checks={failing} testid="finalise-failing" /> : <Msg kind="error">The service reports failing checks.</Msg>}
              <label className="field">
                <span className="lbl">Why is this result accepted anyway? (stored with the finalisation and shown in the audit trail and the report)</span>
                <textarea value={reason} data-testid="override-reason" onChange={(e) => setReason(e.target.value)} />
              </label>
            </>
          )}
          {error && <Msg kind="error" testid="finalise-dialog-error">{error}</Msg>}
        </ConfirmDialog>
      )}
    </Card>
  );
}

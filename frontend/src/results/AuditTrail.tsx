/** Who changed what and when: GET /api/sessions/{id}/audit (oldest first). */
import { useEffect, useState } from 'react';
import { messageOf } from '../api/client';
import { Msg } from '../components/ui';
import { resultsApi, type AuditEvent } from './api';
import './results.css';

/** Secondary details: the request, and for job rows the error's field (the message is in `what`). */
function describe(e: AuditEvent): string {
  const d = (e.detail ?? {}) as Record<string, unknown>;
  const bits: string[] = [];
  if (e.method && e.path) bits.push(`${e.method} ${e.path}`);
  const err = d.error;
  if (err && typeof err === 'object' && (err as Record<string, unknown>).field) bits.push(`field ${String((err as Record<string, unknown>).field)}`);
  if (e.source === 'job' && e.actor) bits.push(`worker ${e.actor}`);
  return bits.join('; ');
}

export function AuditTrail(props: { sessionId: string | number; refreshKey?: unknown; testid?: string }) {
  const tid = props.testid ?? 'audit';
  const [rows, setRows] = useState<AuditEvent[] | null>(null);
  const [error, setError] = useState<string | null>(null);
  useEffect(() => {
    let live = true;
    resultsApi.audit(props.sessionId).then((r) => live && setRows(r)).catch((e) => live && setError(messageOf(e)));
    return () => { live = false; };
  }, [props.sessionId, props.refreshKey]);
  if (error) return <Msg kind="error" testid={`${tid}-error`}>{error}</Msg>;
  if (!rows) return <p className="muted">Loading the audit trail…</p>;
  if (!rows.length) return <p className="muted" data-testid={`${tid}-empty`}>No recorded changes.</p>;
  return (
    <div className="table-wrap">
      <table className="data" data-testid={tid}>
        <thead><tr><th className="left">when</th><th className="left">who</th><th className="left">what</th><th className="left">details</th></tr></thead>
        <tbody>
          {rows.map((e, i) => (
            <tr key={i} data-testid={`${tid}-row-${i}`}>
              <td className="left small"><time dateTime={e.at}>{new Date(e.at).toLocaleString()}</time></td>
              <td className="left" data-testid={`${tid}-who-${i}`}>{e.who || e.actor || '—'}{e.role ? <span className="small muted"> ({e.role})</span> : null}</td>
              <td className="left" data-testid={`${tid}-what-${i}`}>{e.what || e.action}</td>
              <td className="audit-detail">{describe(e)}</td>
            </tr>
          ))}
        </tbody>
      </table>
    </div>
  );
}

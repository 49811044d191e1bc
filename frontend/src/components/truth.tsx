/** Showing the truth about the data: the result's named checks beside the inputs they name, the
 * stored / edited / empty state of an item, a confirmation dialog, and the *New revision* action
 * where the service asks for one. */
import { useState, type ReactNode } from 'react';
import { messageOf } from '../api/client';
import { api } from '../api/service';
import { navigate } from '../route';
import type { Check, SyncState } from '../state/truth';
import { roleBlock, usePermissions } from '../state/roles';
import { Badge, Msg } from './ui';

const KIND = { fail: 'error', warn: 'warn', pass: 'ok' } as const;

function limitText(c: Check): string {
  const u = c.unit ? ` ${c.unit}` : '';
  const num = (v: unknown) => (typeof v === 'number' ? (Math.abs(v) >= 100 ? v.toFixed(1) : v.toPrecision(3)) : JSON.stringify(v));
  const bits: string[] = [];
  if (c.value !== undefined && c.value !== null) bits.push(`value ${num(c.value)}${u}`);
  if (c.limit !== undefined && c.limit !== null) bits.push(`limit ${num(c.limit)}${u}`);
  return bits.length ? ` (${bits.join(', ')})` : '';
}

/** Failing and warning checks (passes are counted, not listed, unless `all`). */
export function ChecksList(props: { checks: Check[]; testid: string; all?: boolean; title?: string }) {
  const shown = props.checks.filter((c) => props.all || c.status !== 'pass');
  const passed = props.checks.filter((c) => c.status === 'pass').length;
  if (!props.checks.length) return null;
  return (
    <div data-testid={props.testid} className="checks">
      {props.title && <h3>{props.title}</h3>}
      {shown.map((c, i) => (
        <Msg key={`${c.id}-${i}`} kind={KIND[c.status]} testid={`${props.testid}-${c.id}`}>
          <strong>{c.status === 'fail' ? 'Check failed' : c.status === 'warn' ? 'Warning' : 'Pass'}: {c.id}</strong>
          {c.field ? <span className="small"> — {c.field}</span> : null}
          <br />
          {c.message}{limitText(c)}
        </Msg>
      ))}
      {!props.all && passed > 0 && <p className="hint" data-testid={`${props.testid}-passed`}>{passed} check{passed === 1 ? '' : 's'} passed.</p>}
    </div>
  );
}

const SYNC_TEXT: Record<SyncState, string> = {
  empty: 'not entered',
  edited: 'edited here, not stored',
  stored: 'stored on the service',
};

export function SyncBadge(props: { state: SyncState; testid: string }) {
  const kind = props.state === 'stored' ? 'ok' : props.state === 'edited' ? 'warn' : 'none';
  return (
    <span data-testid={props.testid} data-state={props.state}>
      <Badge kind={kind}>{SYNC_TEXT[props.state]}</Badge>
    </span>
  );
}

/** A modal confirmation: a question, optional extra content (e.g. a reason field), two buttons. */
export function ConfirmDialog(props: {
  title: string; children: ReactNode; confirm: string; onConfirm: () => void; onCancel: () => void;
  confirmDisabled?: boolean; testid: string;
}) {
  return (
    <div className="dialog-backdrop">
      <div role="dialog" aria-modal="true" aria-labelledby={`${props.testid}-title`} className="dialog card" data-testid={props.testid}>
        <h2 id={`${props.testid}-title`}>{props.title}</h2>
        {props.children}
        <div className="row" style={{ marginTop: '0.75rem' }}>
          <button type="button" className="btn" data-testid={`${props.testid}-cancel`} onClick={props.onCancel}>Cancel</button>
          <span className="spacer" />
          <button type="button" className="btn primary" data-testid={`${props.testid}-confirm`} disabled={props.confirmDisabled} onClick={props.onConfirm}>
            {props.confirm}
          </button>
        </div>
      </div>
    </div>
  );
}

/** True when a refusal of the service asks for a new revision (finalised session or object). */
export function asksForRevision(message: string | null | undefined): boolean {
  return !!message && /revision/i.test(message);
}

/** Plain-words explanation and a button that creates a revision of the session and opens it. */
export function RevisionAction(props: { sessionId: string; step: number; testid?: string }) {
  const tid = props.testid ?? 'new-revision';
  const [error, setError] = useState<string | null>(null);
  const [busy, setBusy] = useState(false);
  const roleOff = roleBlock(usePermissions(), 'edit');
  return (
    <div data-testid={tid} className="fieldset">
      <p>
        This calibration (or another one sharing its calibration object) has been finalised, so its stored inputs can no
        longer change. A <strong>new revision</strong> copies the session into a new, editable session; the finalised one stays as it is.
      </p>
      {error && <Msg kind="error">{error}</Msg>}
      <button
        type="button"
        className="btn primary"
        data-testid={`${tid}-button`}
        disabled={busy || !!roleOff}
        title={roleOff ? `New revision is off: ${roleOff}` : undefined}
        onClick={async () => {
          setBusy(true);
          setError(null);
          try {
            const d = await api.revise(props.sessionId);
            navigate({ page: 'session', id: String(d.id), step: Math.min(5, Math.max(0, props.step)) as 0, view: false });
          } catch (e) {
            setError(messageOf(e));
          } finally {
            setBusy(false);
          }
        }}
      >
        {busy ? 'Creating…' : 'Create a new revision'}
      </button>
    </div>
  );
}

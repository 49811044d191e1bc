/** Past calibrations: filter by robot, date and state (on the server); open any one read-only, or
 * continue one. The list comes a page of PAGE rows at a time, newest first; "More" asks for the
 * next page after the last row shown (keyset paging), so the wizard never asks for everything. */
import { useEffect, useMemo, useState } from 'react';
import { ApiError, messageOf } from '../api/client';
import { api, type RobotOut, type SessionSummary } from '../api/service';
import { Badge, Card, FileButton, Msg } from '../components/ui';
import { navigate } from '../route';
import { fmt } from '../lib/units';
import { roleBlock, usePermissions } from '../state/roles';

/** Rows per page of the sessions list. */
export const PAGE = 50;

/** One page of sessions older than `beforeId` (all when undefined), and whether more follow. */
async function fetchPage(query: Parameters<typeof api.listSessions>[0], beforeId?: number) {
  const r = await api.listSessions({ ...query, limit: PAGE + 1, before_id: beforeId });
  return { rows: r.slice(0, PAGE), more: r.length > PAGE };
}

const STATES = ['draft', 'ready', 'queued', 'running', 'computed', 'failed', 'finalised'] as const;

function stateBadge(s: string) {
  const kind = s === 'computed' || s === 'finalised' ? 'ok' : s === 'failed' ? 'bad' : s === 'running' || s === 'queued' ? 'warn' : 'none';
  return <Badge kind={kind}>{s}</Badge>;
}

export function SessionsList() {
  const perms = usePermissions();
  const [robots, setRobots] = useState<RobotOut[]>([]);
  const [robotId, setRobotId] = useState('');
  const [state, setState] = useState('');
  const [from, setFrom] = useState('');
  const [to, setTo] = useState('');
  const [rows, setRows] = useState<SessionSummary[] | null>(null);
  const [more, setMore] = useState(false);
  const [loadingMore, setLoadingMore] = useState(false);
  const [error, setError] = useState<string | null>(null);
  const [importMsg, setImportMsg] = useState<{ kind: 'ok' | 'error'; text: string; sessionId?: number } | null>(null);
  const [busy, setBusy] = useState(false);
  // a bundle that names no robot waits here until the operator gives its name or serial
  const [pending, setPending] = useState<File | null>(null);
  const [robotName, setRobotName] = useState('');

  const doImport = async (f: File, name?: string) => {
    setImportMsg(null);
    setBusy(true);
    try {
      const r = await api.importBundle(f, { robotName: name, requireRobotName: true });
      setPending(null);
      setRobotName('');
      setImportMsg({ kind: 'ok', text: `Imported ${f.name} as session ${r.session_id} (robot ${r.robot_name ?? r.robot_id}).`, sessionId: r.session_id });
      const p = await fetchPage(query);
      setRows(p.rows);
      setMore(p.more);
      api.listRobots().then(setRobots).catch(() => undefined);
    } catch (e) {
      if (e instanceof ApiError && e.field === 'robot_name' && !name) {
        setPending(f); // ask for the robot's name, then import again
      } else {
        setImportMsg({ kind: 'error', text: messageOf(e) });
      }
    } finally {
      setBusy(false);
    }
  };

  useEffect(() => {
    api.listRobots().then(setRobots).catch(() => setRobots([]));
  }, []);

  const query = useMemo(() => ({
    robot_id: robotId ? Number(robotId) : undefined,
    state: state || undefined,
    created_after: from ? `${from}T00:00:00Z` : undefined,
    created_before: to ? `${to}T23:59:59Z` : undefined,
  }), [robotId, state, from, to]);

  useEffect(() => {
    let live = true;
    setError(null);
    fetchPage(query)
      .then((p) => {
        if (!live) return;
        setRows(p.rows);
        setMore(p.more);
      })
      .catch((e) => live && setError(messageOf(e)));
    return () => {
      live = false;
    };
  }, [query]);

  const loadMore = async () => {
    if (!rows?.length) return;
    setLoadingMore(true);
    setError(null);
    try {
      const p = await fetchPage(query, rows[rows.length - 1].id);
      setRows([...rows, ...p.rows]);
      setMore(p.more);
    } catch (e) {
      setError(messageOf(e));
    } finally {
      setLoadingMore(false);
    }
  };

  return (
    <div data-testid="screen-sessions">
      <h1>Calibrations</h1>
      <Card title="Filter" testid="sessions-filter">
        <div className="grid" style={{ gridTemplateColumns: 'repeat(auto-fit, minmax(min(100%, 200px), 1fr))' }}>
          <label className="field">
            <span className="lbl">Robot</span>
            <select value={robotId} data-testid="filter-robot" onChange={(e) => setRobotId(e.target.value)}>
              <option value="">All robots</option>
              {distinctRobots(robots).map((r) => <option key={r.id} value={r.id}>{r.name ?? `robot ${r.id}`}</option>)}
            </select>
            {robotId && <a className="btn small" href={`#/robots/${robotId}`} data-testid="robot-history-link">History of this robot</a>}
          </label>
          <label className="field">
            <span className="lbl">State</span>
            <select value={state} data-testid="filter-state" onChange={(e) => setState(e.target.value)}>
              <option value="">Any state</option>
              {STATES.map((s) => <option key={s} value={s}>{s}</option>)}
            </select>
          </label>
          <label className="field">
            <span className="lbl">From</span>
            <input type="date" value={from} data-testid="filter-from" onChange={(e) => setFrom(e.target.value)} />
          </label>
          <label className="field">
            <span className="lbl">To</span>
            <input type="date" value={to} data-testid="filter-to" onChange={(e) => setTo(e.target.value)} />
          </label>
        </div>
      </Card>
      {error && <Msg kind="error" testid="sessions-error">{error}</Msg>}
      <Card
        title="Sessions"
        actions={
          <>
            {perms.edit ? (
              <>
                <FileButton
                  label={busy ? 'Importing…' : 'Import bundle (zip)'}
                  accept=".zip,application/zip"
                  testid="import-bundle"
                  disabled={busy}
                  onFiles={([f]) => doImport(f)}
                />
                <a className="btn primary" href="#/new" data-testid="start-new">New calibration</a>
              </>
            ) : <span className="hint" data-testid="sessions-role">Import and New calibration are off: {roleBlock(perms, 'edit')}.</span>}
          </>
        }
      >
        {pending && (
          <form className="robot-name-ask" data-testid="import-robot-name" onSubmit={(e) => { e.preventDefault(); if (robotName.trim()) void doImport(pending, robotName.trim()); }}>
            <Msg kind="info">{pending.name} names no robot. Give the robot's name or serial, so that its calibrations are kept together.</Msg>
            <label className="field">
              <span className="lbl">Robot name or serial</span>
              <input value={robotName} data-testid="import-robot-name-input" list="known-robots" maxLength={200} onChange={(e) => setRobotName(e.target.value)} autoFocus />
              <datalist id="known-robots">{distinctRobots(robots).filter((r) => r.name).map((r) => <option key={r.id} value={r.name ?? ''} />)}</datalist>
            </label>
            <button type="submit" className="btn primary" data-testid="import-robot-name-ok" disabled={busy || !robotName.trim()}>Import</button>{' '}
            <button type="button" className="btn" data-testid="import-robot-name-cancel" onClick={() => { setPending(null); setRobotName(''); }}>Cancel</button>
          </form>
        )}
        {importMsg && <Msg kind={importMsg.kind} testid="import-msg">{importMsg.text}</Msg>}
        {importMsg?.sessionId !== undefined && (
          <button type="button" className="btn primary" data-testid="import-open"
            onClick={() => navigate({ page: 'session', id: String(importMsg.sessionId), step: 1, view: false })}>
            Open session {importMsg.sessionId}
          </button>
        )}
        {rows === null && !error && <p className="muted">Loading…</p>}
        {rows && rows.length === 0 && <p className="muted" data-testid="sessions-empty">No sessions match.</p>}
        {rows && rows.length > 0 && (
          <div className="table-wrap">
            <table className="data" data-testid="sessions-table">
              <thead>
                <tr><th>Session</th><th>Robot</th><th>Created</th><th>State</th><th>H_ccs_rcs: t [mm], rotation [°]</th><th>e_perp mean</th><th>Worst check</th><th>Chain / captures / shots</th><th></th></tr>
              </thead>
              <tbody>
                {rows.map((r) => (
                  <tr key={r.id} data-testid={`session-row-${r.id}`}>
                    <td>
                      <strong>{r.id}</strong> <span className="row-name" title={r.name ?? undefined}>{r.name ?? ''}</span>
                      {r.revision > 1 && <span className="hint"> rev. {r.revision}</span>}
                    </td>
                    <td><a href={`#/robots/${r.robot.id}`} data-testid={`robot-link-${r.id}`}>{r.robot.name ?? `robot ${r.robot.id}`}</a></td>
                    <td>{new Date(r.created_at).toLocaleString()}</td>
                    <td>{stateBadge(r.state)}</td>
                    <FiguresCells r={r} />
                    <td>{r.n_chain} / {r.n_captures} / {r.n_shots}</td>
                    <td style={{ whiteSpace: 'nowrap' }}>
                      <button type="button" className="btn small" data-testid={`open-${r.id}`} onClick={() => navigate({ page: 'session', id: String(r.id), step: r.latest_result_id ? 5 : 0, view: true })}>
                        Open
                      </button>{' '}
                      {r.state !== 'finalised' && perms.edit && (
                        <button type="button" className="btn small" data-testid={`continue-${r.id}`} onClick={() => navigate({ page: 'session', id: String(r.id), step: 1, view: false })}>
                          Continue
                        </button>
                      )}
                      {r.state === 'finalised' && perms.edit && <NewRevisionButton id={r.id} />}
                    </td>
                  </tr>
                ))}
              </tbody>
            </table>
          </div>
        )}
        {rows && rows.length > 0 && (
          <div className="row">
            <span className="muted" data-testid="sessions-count">
              {rows.length} session{rows.length === 1 ? '' : 's'} shown{more ? ', newest first' : ''}
            </span>
            {more && (
              <button type="button" className="btn" data-testid="sessions-more" disabled={loadingMore} onClick={loadMore}>
                {loadingMore ? 'Loading…' : `Show ${PAGE} more`}
              </button>
            )}
          </div>
        )}
      </Card>
    </div>
  );
}

/** The latest result's figures: translation and rotation angle of H_ccs_rcs, e_perp mean, worst check. */
function FiguresCells(props: { r: SessionSummary }) {
  const f = props.r.figures;
  const id = props.r.id;
  if (!f) return <><td className="muted">—</td><td className="muted">—</td><td className="muted">—</td></>;
  const w = f.worst_check;
  return (
    <>
      <td className="sessions-figures" data-testid={`figures-${id}`}>
        ({f.translation_mm.map((x) => fmt(x, 1)).join(', ')}) mm, {fmt(f.rotation_angle_deg, 2)}°
        {f.solution !== 'sequential' && <span className="hint"> {f.solution}</span>}
        {f.sigma_translation_mm && (
          <div className="hint" data-testid={`sigma-${id}`}>
            σ ≤ {fmt(Math.max(...f.sigma_translation_mm), 2)} mm{f.sigma_rotation_deg ? `, ${fmt(Math.max(...f.sigma_rotation_deg), 3)}°` : ''} (largest axis, 1σ)
          </div>
        )}
      </td>
      <td className="sessions-figures" data-testid={`eperp-${id}`}>{f.e_perp_mean_mm === null || f.e_perp_mean_mm === undefined ? '—' : `${fmt(f.e_perp_mean_mm, 2)} mm`}</td>
      <td data-testid={`worst-${id}`}>
        {w ? <Badge kind={w.status === 'fail' ? 'bad' : 'warn'}>{w.status}: {w.id}</Badge> : <Badge kind="ok">no failing check</Badge>}
      </td>
    </>
  );
}

/** A new editable revision of a finalised session, opened at its set-up. */
function NewRevisionButton(props: { id: number }) {
  const [busy, setBusy] = useState(false);
  const [error, setError] = useState<string | null>(null);
  return (
    <>
      <button
        type="button"
        className="btn small"
        data-testid={`revise-${props.id}`}
        disabled={busy}
        onClick={async () => {
          setBusy(true);
          setError(null);
          try {
            const d = await api.revise(props.id);
            navigate({ page: 'session', id: String(d.id), step: 0, view: false });
          } catch (e) {
            setError(messageOf(e));
          } finally {
            setBusy(false);
          }
        }}
      >
        {busy ? 'Creating…' : 'New revision'}
      </button>
      {error && <Msg kind="error" testid={`revise-${props.id}-error`}>{error}</Msg>}
    </>
  );
}

/** One entry per robot: robot records of the same name are one robot (the first record stands for it). */
export function distinctRobots(robots: RobotOut[]): RobotOut[] {
  const seen = new Set<string>();
  return robots.filter((r) => {
    const key = r.name ? `n:${r.name}` : `id:${r.id}`;
    if (seen.has(key)) return false;
    seen.add(key);
    return true;
  });
}

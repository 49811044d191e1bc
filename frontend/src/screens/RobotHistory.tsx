/** The history of one robot: its calibrations over time, the drift of H_ccs_rcs against the first
 * one per CCS axis with each calibration's 1-sigma band, and whether the camera looks moved. */
import { useEffect, useState } from 'react';
import { messageOf } from '../api/client';
import { api, type RobotHistory, type RobotHistoryEntry } from '../api/service';
import { Badge, Card, Msg } from '../components/ui';
import { navigate } from '../route';
import { fmt } from '../lib/units';

const AXES = ['x', 'y', 'z'] as const;
const COLOURS = ['#b3261e', '#1d7a34', '#1f5fd6'];

export function RobotHistoryPage(props: { id: string }) {
  const [h, setH] = useState<RobotHistory | null>(null);
  const [error, setError] = useState<string | null>(null);
  useEffect(() => {
    let live = true;
    api.robotHistory(props.id).then((r) => live && setH(r)).catch((e) => live && setError(messageOf(e)));
    return () => {
      live = false;
    };
  }, [props.id]);
  if (error) return <Msg kind="error" testid="history-error">{error}</Msg>;
  if (!h) return <p className="muted">Loading…</p>;
  const name = h.robot.name ?? `robot ${h.robot.id} (unnamed)`;
  const moved = h.entries.filter((e) => e.moved);
  return (
    <div data-testid="screen-robot-history">
      <h1>Robot {name}</h1>
      <p className="hint" data-testid="history-summary">
        {h.entries.length} calibration(s) of {h.n_sessions} session(s)
        {h.robot_ids.length > 1 ? `; ${h.robot_ids.length} robot records of this name merged` : ''}. Drift against the first
        calibration (session {h.reference_session_id ?? '—'}), in the robot camera's frame CCS.
      </p>
      {h.entries.length > 1 && (
        moved.length
          ? <Msg kind="warn" testid="history-moved">The camera looks moved in session(s) {moved.map((e) => e.session_id).join(', ')}: a translation axis differs from the first calibration by more than 3 sigma.</Msg>
          : <Msg kind="ok" testid="history-moved">No calibration differs from the first by more than 3 sigma on a translation axis.</Msg>
      )}
      {h.entries.length === 0 && <p className="muted" data-testid="history-empty">No computed calibration of this robot yet.</p>}
      {h.entries.length > 0 && (
        <>
          <Card title="Drift of the translation of H_ccs_rcs [mm]" testid="history-translation">
            <DriftPlot entries={h.entries} value={(e) => e.drift_translation_mm} sigma={(e) => e.sigma_translation_mm ?? null} unit="mm" testid="drift-t" />
          </Card>
          <Card title="Drift of the rotation of H_ccs_rcs [°]" testid="history-rotation">
            <DriftPlot entries={h.entries} value={(e) => e.drift_rotation_deg} sigma={(e) => e.sigma_rotation_deg ?? null} unit="°" testid="drift-r" />
          </Card>
          <Card title="Calibrations" testid="history-calibrations">
            <div className="table-wrap">
              <table className="data" data-testid="history-table">
                <thead>
                  <tr><th>Session</th><th>Computed</th><th>t [mm]</th><th>σ t [mm]</th><th>drift [mm]</th><th>drift [°]</th><th>moved</th><th></th></tr>
                </thead>
                <tbody>
                  {h.entries.map((e) => (
                    <tr key={e.session_id} data-testid={`history-row-${e.session_id}`}>
                      <td><strong>{e.session_id}</strong> {e.session_name ?? ''}{e.finalised && <span className="hint"> finalised</span>}</td>
                      <td>{new Date(e.computed_at).toLocaleString()}</td>
                      <td>({e.translation_mm.map((v) => fmt(v, 1)).join(', ')})</td>
                      <td>{e.sigma_translation_mm ? `(${e.sigma_translation_mm.map((v) => fmt(v, 2)).join(', ')})` : '—'}</td>
                      <td data-testid={`history-drift-${e.session_id}`}>{fmt(e.drift_mm, 2)}</td>
                      <td>{fmt(e.drift_angle_deg, 3)}</td>
                      <td>{e.moved === null || e.moved === undefined ? <span className="muted">—</span> : e.moved ? <Badge kind="bad">moved</Badge> : <Badge kind="ok">no</Badge>}</td>
                      <td>
                        <button type="button" className="btn small" data-testid={`history-open-${e.session_id}`} onClick={() => navigate({ page: 'session', id: String(e.session_id), step: 5, view: true })}>
                          Open
                        </button>
                      </td>
                    </tr>
                  ))}
                </tbody>
              </table>
            </div>
          </Card>
        </>
      )}
    </div>
  );
}

/** Drift per axis (x, y, z) over the calibrations in time order, each point with its ±1 sigma band. */
export function DriftPlot(props: {
  entries: RobotHistoryEntry[];
  value: (e: RobotHistoryEntry) => readonly number[];
  sigma: (e: RobotHistoryEntry) => readonly number[] | null;
  unit: string;
  testid: string;
}) {
  const W = 640;
  const H = 240;
  const m = { l: 56, r: 16, t: 16, b: 40 };
  const n = props.entries.length;
  const lim = Math.max(1e-3, ...props.entries.flatMap((e) => {
    const v = props.value(e);
    const s = props.sigma(e);
    return AXES.map((_, i) => Math.abs(v[i]) + (s ? s[i] : 0));
  })) * 1.15;
  const x = (k: number) => m.l + (n === 1 ? (W - m.l - m.r) / 2 : (k * (W - m.l - m.r)) / (n - 1));
  const y = (v: number) => m.t + ((lim - v) / (2 * lim)) * (H - m.t - m.b);
  const dx = (k: number, i: number) => x(k) + (i - 1) * 6; // the three axes side by side
  return (
    <svg className="drift-plot" viewBox={`0 0 ${W} ${H}`} style={{ width: '100%', height: 'auto' }} role="img"
      aria-label={`Drift per axis in ${props.unit} over ${n} calibrations, with 1-sigma bands`} data-testid={props.testid}>
      <rect x={m.l} y={m.t} width={W - m.l - m.r} height={H - m.t - m.b} fill="#fafbfc" stroke="#d5dbe2" />
      <line x1={m.l} y1={y(0)} x2={W - m.r} y2={y(0)} stroke="#9aa5b1" />
      <text x={m.l - 6} y={m.t + 10} fontSize={11} textAnchor="end" fill="#5b6775">+{fmt(lim, 2)}</text>
      <text x={m.l - 6} y={y(0) + 4} fontSize={11} textAnchor="end" fill="#5b6775">0</text>
      <text x={m.l - 6} y={H - m.b} fontSize={11} textAnchor="end" fill="#5b6775">−{fmt(lim, 2)}</text>
      <text x={m.l} y={11} fontSize={11} fill="#5b6775">[{props.unit}]</text>
      {AXES.map((a, i) => {
        const pts = props.entries.map((e, k) => `${dx(k, i)},${y(props.value(e)[i])}`).join(' ');
        return (
          <g key={a} data-testid={`${props.testid}-axis-${a}`}>
            {props.entries.map((e, k) => {
              const s = props.sigma(e);
              const v = props.value(e)[i];
              return s ? (
                <rect key={k} data-testid={`${props.testid}-band-${a}-${k}`} x={dx(k, i) - 2.5} width={5} y={y(v + s[i])} height={Math.max(1, y(v - s[i]) - y(v + s[i]))}
                  fill={COLOURS[i]} fillOpacity={0.25} />
              ) : null;
            })}
            <polyline points={pts} fill="none" stroke={COLOURS[i]} strokeWidth={1.5} />
            {props.entries.map((e, k) => (
              <circle key={k} cx={dx(k, i)} cy={y(props.value(e)[i])} r={3.5} fill={COLOURS[i]} data-testid={`${props.testid}-pt-${a}-${k}`}>
                <title>{`session ${e.session_id}, ${a}: ${fmt(props.value(e)[i], 3)} ${props.unit}${props.sigma(e) ? ` ± ${fmt(props.sigma(e)![i], 3)}` : ''}`}</title>
              </circle>
            ))}
          </g>
        );
      })}
      {props.entries.map((e, k) => (
        <text key={k} x={x(k)} y={H - m.b + 16} fontSize={11} textAnchor="middle" fill="#5b6775">{`#${e.session_id}`}</text>
      ))}
      {AXES.map((a, i) => (
        <text key={a} x={m.l + 8 + i * 40} y={H - 6} fontSize={12} fill={COLOURS[i]}>■ {a}</text>
      ))}
      <text x={W - m.r} y={H - 6} fontSize={11} textAnchor="end" fill="#5b6775">bars: ±1σ of each calibration</text>
    </svg>
  );
}

/** Studies (the paper's Section 3): a list, a form to create one from computed sessions, and a
 * study's precision and accuracy tables with their interactive scatter plots. */
import { useEffect, useMemo, useState } from 'react';
import { messageOf } from '../api/client';
import { api, type SessionSummary } from '../api/service';
import { Badge, Card, Msg, TextField } from '../components/ui';
import { navigate } from '../route';
import { resultsApi, studyPlotUrl, studyReportUrl, type AccuracyRow, type PrecisionRow, type StudyDoc, type StudySummary } from '../results/api';
import { fmt } from '../results/format';
import { DeviationScatter, GroupLegend, StudyOffsetScatter, type PickedPoint } from '../results/StudyCharts';
import '../results/results.css';

const errText = (e: unknown) => (messageOf(e));

export function StudiesPage() {
  const [rows, setRows] = useState<StudySummary[] | null>(null);
  const [error, setError] = useState<string | null>(null);
  const [creating, setCreating] = useState(false);
  useEffect(() => {
    resultsApi.studies().then(setRows).catch((e) => setError(errText(e)));
  }, []);
  return (
    <div data-testid="screen-studies">
      <div className="subnav"><a className="btn" href="#/" data-testid="studies-back">← Calibrations</a><a className="btn" href="#/planner">Planner</a></div>
      <h1>Studies</h1>
      <p className="hint">A study compares groups of calibrations (e.g. Scene A and Scene B): their precision (spread about the group mean) and their accuracy against the evaluation shots of a session.</p>
      {error && <Msg kind="error" testid="studies-error">{error}</Msg>}
      <Card title="Studies" testid="studies-list" actions={!creating && <button type="button" className="btn primary" data-testid="study-new" onClick={() => setCreating(true)}>New study</button>}>
        {rows === null ? <p className="muted">Loading…</p> : rows.length === 0 ? <p className="muted" data-testid="studies-empty">No study yet.</p> : (
          <div className="table-wrap">
            <table className="data">
              <thead><tr><th>study</th><th className="left">groups</th><th>created</th><th></th></tr></thead>
              <tbody>
                {rows.map((s) => (
                  <tr key={s.id} data-testid={`study-row-${s.id}`}>
                    <td>{s.name}{s.description ? <div className="small muted">{s.description}</div> : null}</td>
                    <td className="left">{s.groups.map((g) => `${g.name} (${g.n_members})`).join(', ')}</td>
                    <td className="small">{new Date(s.created_at).toLocaleDateString()}</td>
                    <td><a className="btn small" href={`#/studies/${s.id}`} data-testid={`study-open-${s.id}`}>Open</a></td>
                  </tr>
                ))}
              </tbody>
            </table>
          </div>
        )}
      </Card>
      {creating && <CreateStudy onCancel={() => setCreating(false)} />}
    </div>
  );
}

interface GroupDraft { name: string; members: number[]; evaluation: string }

function CreateStudy(props: { onCancel: () => void }) {
  const [sessions, setSessions] = useState<SessionSummary[]>([]);
  const [name, setName] = useState('');
  const [groups, setGroups] = useState<GroupDraft[]>([{ name: 'Group 1', members: [], evaluation: '' }, { name: 'Group 2', members: [], evaluation: '' }]);
  const [error, setError] = useState<string | null>(null);
  const [busy, setBusy] = useState(false);
  useEffect(() => {
    api.listSessions({ limit: 500 }).then(setSessions).catch((e) => setError(errText(e)));
  }, []);
  const computed = sessions.filter((s) => s.latest_result_id !== null);
  const withShots = sessions.filter((s) => s.n_shots > 0);
  const set = (k: number, g: Partial<GroupDraft>) => setGroups((gs) => gs.map((x, i) => (i === k ? { ...x, ...g } : x)));
  const problems: string[] = [];
  if (!name.trim()) problems.push('a study name');
  groups.forEach((g, k) => {
    if (!g.name.trim()) problems.push(`a name for group ${k + 1}`);
    if (!g.members.length) problems.push(`at least one calibration in ${g.name || `group ${k + 1}`}`);
  });
  const submit = async () => {
    setBusy(true);
    setError(null);
    try {
      const r = await resultsApi.createStudy({
        name: name.trim(),
        groups: groups.map((g) => ({ name: g.name.trim(), members: g.members.map((id) => ({ session_id: id })), evaluation_session_id: g.evaluation ? Number(g.evaluation) : null })),
      });
      navigate({ page: 'study', id: String(r.id) });
    } catch (e) {
      setError(errText(e));
    } finally {
      setBusy(false);
    }
  };
  return (
    <Card title="New study" testid="study-create">
      <TextField label="Name" value={name} onChange={setName} testid="study-name" placeholder="e.g. Scene A vs Scene B" />
      <p className="hint">Pick computed sessions into named groups; a session stands for its newest result. The evaluation session's reference point and shots test the group.</p>
      {groups.map((g, k) => (
        <div className="group-box" key={k} data-testid={`study-group-${k}`}>
          <div className="row">
            <TextField label={`Group ${k + 1}`} value={g.name} onChange={(v) => set(k, { name: v })} testid={`study-group-${k}-name`} />
            <label className="field">
              <span className="lbl">Evaluation session</span>
              <select value={g.evaluation} data-testid={`study-group-${k}-eval`} onChange={(e) => set(k, { evaluation: e.target.value })}>
                <option value="">none (precision only)</option>
                {withShots.map((s) => <option key={s.id} value={s.id}>{s.id}: {s.name ?? 'session'} ({s.n_shots} shots)</option>)}
              </select>
            </label>
            {groups.length > 1 && <button type="button" className="btn danger" data-testid={`study-group-${k}-remove`} onClick={() => setGroups((gs) => gs.filter((_, i) => i !== k))}>Remove group</button>}
          </div>
          <div className="pick-list" role="group" aria-label={`Calibrations of ${g.name}`}>
            {computed.map((s) => {
              const on = g.members.includes(s.id);
              return (
                <label key={s.id} className="check">
                  <input type="checkbox" checked={on} data-testid={`study-group-${k}-session-${s.id}`}
                    onChange={() => set(k, { members: on ? g.members.filter((x) => x !== s.id) : [...g.members, s.id] })} />
                  <span>{s.id}: {s.name ?? 'session'} <span className="small muted">({s.robot?.name ?? 'robot'}, {new Date(s.created_at).toLocaleDateString()})</span></span>
                </label>
              );
            })}
            {!computed.length && <p className="muted">No computed session yet.</p>}
          </div>
        </div>
      ))}
      <div className="row">
        <button type="button" className="btn" data-testid="study-add-group" onClick={() => setGroups((gs) => [...gs, { name: `Group ${gs.length + 1}`, members: [], evaluation: '' }])}>Add a group</button>
        <span className="spacer" />
        <button type="button" className="btn" onClick={props.onCancel}>Cancel</button>
        <button type="button" className="btn primary" disabled={busy || problems.length > 0} data-testid="study-create-submit" onClick={submit}>Create the study</button>
      </div>
      {problems.length > 0 && <p className="hint" data-testid="study-create-missing">Still needed: {problems.join('; ')}</p>}
      {error && <Msg kind="error" testid="study-create-error">{error}</Msg>}
    </Card>
  );
}

export function PrecisionTable(props: { rows: PrecisionRow[]; testid: string }) {
  return (
    <div className="table-wrap">
      <table className="data" data-testid={props.testid}>
        <thead><tr><th>group</th><th>N</th><th>RMS [mm]</th><th>RMS [deg]</th><th>max pair [mm]</th><th>max pair [deg]</th></tr></thead>
        <tbody>
          {props.rows.map((r, i) => (
            <tr key={r.group} data-testid={`${props.testid}-row-${i}`}>
              <td>{r.group}</td><td>{r.n}</td><td>{fmt(r.rms_translation_mm, 3)}</td><td>{fmt(r.rms_rotation_deg, 4)}</td>
              <td>{fmt(r.max_pair_translation_mm, 3)}</td><td>{fmt(r.max_pair_rotation_deg, 4)}</td>
            </tr>
          ))}
        </tbody>
      </table>
    </div>
  );
}

export function AccuracyTable(props: { rows: AccuracyRow[]; testid: string }) {
  return (
    <div className="table-wrap">
      <table className="data" data-testid={props.testid}>
        <thead>
          <tr><th rowSpan={2}>group</th><th colSpan={4}>e<sub>⊥</sub> [cm]</th><th colSpan={4}>e<sub>px</sub> [px]</th><th rowSpan={2}>N</th><th rowSpan={2}>within 1 cm</th></tr>
          <tr><th>mean</th><th>RMS</th><th>max</th><th>median</th><th>mean</th><th>RMS</th><th>max</th><th>median</th></tr>
        </thead>
        <tbody>
          {props.rows.map((r, i) => (
            <tr key={r.group} data-testid={`${props.testid}-row-${i}`}>
              <td>{r.group}{r.evaluation_set ? <div className="small muted">{r.evaluation_set}</div> : null}</td>
              <td>{fmt(r.e_perp_cm.mean, 3)}</td><td>{fmt(r.e_perp_cm.rms, 3)}</td><td>{fmt(r.e_perp_cm.max, 3)}</td><td>{fmt(r.e_perp_cm.median, 3)}</td>
              <td>{fmt(r.e_px.mean, 2)}</td><td>{fmt(r.e_px.rms, 2)}</td><td>{fmt(r.e_px.max, 2)}</td><td>{fmt(r.e_px.median, 2)}</td>
              <td>{r.n}{r.n_calibrations !== undefined ? <div className="small muted">{r.n_calibrations} × {r.n_shots}</div> : null}</td>
              <td>{fmt(r.within_1cm_percent, 1)} %<div className="small muted">{r.n_within_1cm} of {r.n}</div></td>
            </tr>
          ))}
        </tbody>
      </table>
    </div>
  );
}

function PointInfo(props: { point: PickedPoint | null; doc: StudyDoc; testid: string }) {
  const p = props.point;
  if (!p) return <p className="hint point-info" data-testid={props.testid} data-empty="true">Tap a point to see its calibration{props.doc.groups.some((g) => g.offset_scatter.length) ? ' and shot' : ''}.</p>;
  const mem = props.doc.members?.[p.calibration];
  return (
    <div className="msg info point-info" role="status" data-testid={props.testid} data-calibration={p.calibration} data-shot={p.shot ?? ''} data-group={p.group}>
      <strong data-testid={`${props.testid}-calibration`}>{p.calibration}</strong> ({p.group})
      {p.shot !== undefined && <> — <span data-testid={`${props.testid}-shot`}>shot {p.shot + 1}</span></>}
      {mem?.session_id ? <> — <a className="btn small" href={`#/s/${mem.session_id}/5?view=1`} data-testid="study-pick-session">session {mem.session_id}</a></> : null}
      <div className="small">
        {p.kind === 'deviation'
          ? <>deviation x {fmt(p.values.x_mm, 2)} mm, y {fmt(p.values.y_mm, 2)} mm, z {fmt(p.values.z_mm, 2)} mm{p.values.rotation_deg !== undefined ? `, rotation ${fmt(p.values.rotation_deg, 3)}°` : ''}</>
          : <>offset dx {fmt(p.values.dx_px, 2)} px, dy {fmt(p.values.dy_px, 2)} px; e⊥ {fmt(p.values.e_perp_mm !== undefined ? p.values.e_perp_mm / 10 : undefined, 3)} cm, e<sub>px</sub> {fmt(p.values.e_px, 2)} px</>}
      </div>
    </div>
  );
}

export function StudyPage(props: { id: string }) {
  const [doc, setDoc] = useState<StudyDoc | null>(null);
  const [error, setError] = useState<string | null>(null);
  const [picked, setPicked] = useState<PickedPoint | null>(null);
  useEffect(() => {
    setDoc(null);
    resultsApi.study(props.id).then(setDoc).catch((e) => setError(errText(e)));
  }, [props.id]);
  const hasOffsets = useMemo(() => !!doc?.groups.some((g) => g.offset_scatter.length), [doc]);
  return (
    <div data-testid="screen-study">
      <div className="subnav"><a className="btn" href="#/studies" data-testid="study-back">← Studies</a></div>
      {error && <Msg kind="error" testid="study-error">{error}</Msg>}
      {!doc && !error && <p className="muted">Computing the study…</p>}
      {doc && (
        <>
          <h1 data-testid="study-title">{doc.name}</h1>
          {doc.description && <p>{doc.description}</p>}
          {(doc.pending?.length ?? 0) > 0 && <Msg kind="warn" testid="study-pending">{doc.pending!.length} session(s) have no result yet and are left out: {doc.pending!.map((p) => `${p.session_id} (${p.group})`).join(', ')}</Msg>}
          <Card title="Report and plots" testid="study-links">
            <div className="row">
              <a className="btn primary" href={studyReportUrl(doc.id)} download data-testid="study-report">PDF report</a>
              <a className="btn" href={studyPlotUrl(doc.id, 'precision', 'svg')} target="_blank" rel="noreferrer" data-testid="study-plot-precision">Precision plot (SVG)</a>
              <a className="btn" href={studyPlotUrl(doc.id, 'precision', 'png')} download>PNG</a>
              <a className="btn" href={studyPlotUrl(doc.id, 'accuracy', 'svg')} target="_blank" rel="noreferrer" data-testid="study-plot-accuracy">Accuracy plot (SVG)</a>
              <a className="btn" href={studyPlotUrl(doc.id, 'accuracy', 'png')} download>PNG</a>
            </div>
          </Card>
          <Card title="Precision" testid="study-precision">
            <PrecisionTable rows={doc.precision_table} testid="precision-table" />
            <h3 style={{ marginTop: '0.8rem' }}>Deviation of the H_ccs_rcs translations from the group mean (CCS)</h3>
            <GroupLegend groups={doc.groups.map((g) => ({ name: g.name, n: g.deviation_scatter.length }))} />
            <DeviationScatter groups={doc.groups} selected={picked} onPick={setPicked} testid="deviation" />
            <PointInfo point={picked?.kind === 'deviation' ? picked : null} doc={doc} testid="deviation-info" />
          </Card>
          <Card title="Accuracy" testid="study-accuracy">
            {doc.accuracy_table.length ? <AccuracyTable rows={doc.accuracy_table} testid="accuracy-table" /> : <p className="muted">No group has an evaluation session.</p>}
            {hasOffsets && (
              <>
                <h3 style={{ marginTop: '0.8rem' }}>Measured image point − reprojected ground truth</h3>
                <GroupLegend groups={doc.groups.filter((g) => g.offset_scatter.length).map((g) => ({ name: g.name, n: g.offset_scatter.length }))} />
                <div className="media-row">
                  <StudyOffsetScatter groups={doc.groups} selected={picked} onPick={setPicked} testid="offsets" />
                  <div>
                    <PointInfo point={picked?.kind === 'offset' ? picked : null} doc={doc} testid="offset-info" />
                    <p className="hint">Dashed: image points {(doc.circle_radii_mm ?? [10, 40]).map((r) => `${r / 10} cm`).join(' and ')} from the reference point, perpendicular to the line of sight, projected with the group's mean calibration — for the tapped shot, else for the shot at the median depth.</p>
                    {picked?.kind === 'offset' && <button type="button" className="btn" onClick={() => setPicked(null)}>Clear the selection</button>}
                  </div>
                </div>
              </>
            )}
          </Card>
          <Card title="Calibrations" testid="study-members">
            <div className="table-wrap">
              <table className="data">
                <thead><tr><th>calibration</th><th className="left">group</th><th>session</th><th>result</th></tr></thead>
                <tbody>
                  {Object.entries(doc.members ?? {}).map(([n, m]) => (
                    <tr key={n}><td>{n}</td><td className="left">{m.group}</td><td>{m.session_id ? <a className="btn small" href={`#/s/${m.session_id}/5?view=1`} data-testid={`study-member-${n}`} aria-label={`open session ${m.session_id}`}>session {m.session_id}</a> : '—'}</td><td>{m.result_id ?? '—'}</td></tr>
                  ))}
                </tbody>
              </table>
            </div>
            {Object.entries(doc.evaluation_sessions ?? {}).map(([k, sid]) => <p key={k} className="hint">Evaluation set <Badge kind="none">{k}</Badge> from session {sid}.</p>)}
          </Card>
        </>
      )}
    </div>
  );
}

/** The joint adjustment block of a result (`result.adjusted`, docs/adjustment.md): the adjusted
 * H_ccs_rcs beside the sequential one and their difference, sigma per axis, the plates' print
 * scales with their `plates.print_scale` warnings, the error budget as a table and as a stacked
 * bar chart of each group's variance share per axis, outliers by name. */
import { rotationVectorDeg, translation, type Mat4 } from '../lib/pose';
import { Badge, Msg } from '../components/ui';
import type { Check } from '../state/truth';
import type { Adjusted, Budget, PlateScale } from './api';
import { AXES6 } from './api';
import { budgetColour, fmt, pct } from './format';
import './results.css';

/** Why a print scale was held, in words (`adjusted.plate_scale.<plate>.held`). */
const HELD_REASON: Record<string, string> = {
  setting: 'settings.plate_scale',
  'not observable': 'not observable with these images and captures',
  'not significant': 'the data agree with this size within 3 σ',
};

const AXIS_LABEL = ['rx [deg]', 'ry [deg]', 'rz [deg]', 'tx [mm]', 'ty [mm]', 'tz [mm]'];

/** Rotation angle [deg] of A·B⁻¹ (both rotations of 4 × 4 matrices). */
export function rotationDiffDeg(A: Mat4, B: Mat4): number {
  let tr = 0;
  for (let i = 0; i < 3; i++) for (let k = 0; k < 3; k++) tr += A[i][k] * B[i][k];
  return (Math.acos(Math.max(-1, Math.min(1, (tr - 1) / 2))) * 180) / Math.PI;
}

/** The result's `checks` (with `plates.print_scale`) are passed in by the result step; without
 * them the adjusted block's own checks are used. */
export function AdjustmentBlock(props: { adjusted: Adjusted | null | undefined; sequentialH: Mat4; checks?: Check[]; testid?: string }) {
  const tid = props.testid ?? 'adjusted';
  const a = props.adjusted;
  if (!a) {
    return <p className="muted" data-testid={`${tid}-none`}>This result has no joint adjustment (computed without it).</p>;
  }
  if (a.error || !a.H_ccs_rcs) {
    return <Msg kind="error" testid={`${tid}-error`}>The joint adjustment failed: {a.error ?? 'no adjusted pose in the result'}. The sequential result above stands.</Msg>;
  }
  const seqH = a.sequential?.H_ccs_rcs ?? props.sequentialH;
  const ta = translation(a.H_ccs_rcs);
  const ts = translation(seqH);
  const ra = rotationVectorDeg(a.H_ccs_rcs);
  const rs = rotationVectorDeg(seqH);
  const dt = [ta[0] - ts[0], ta[1] - ts[1], ta[2] - ts[2]];
  const dtn = a.sequential?.difference_translation_mm ?? Math.hypot(dt[0], dt[1], dt[2]);
  const drn = a.sequential?.difference_rotation_deg ?? rotationDiffDeg(a.H_ccs_rcs, seqH);
  const sg = a.sigmas?.H_ccs_rcs ?? (a.sigmas?.translation_mm ? { translation_mm: a.sigmas.translation_mm, rotation_deg: a.sigmas.rotation_deg ?? [] } : null);
  const sgInv = a.sigmas?.H_rcs_ccs;
  const outliers = a.outliers ?? [];
  return (
    <div data-testid={tid}>
      <p className="hint">
        One least-squares problem over every corner, nest and robot reading ({a.n_observations ?? '—'} observations, {a.n_unknowns ?? '—'} unknowns,
        variance factor {fmt(a.variance_factor, 3)}){' '}
        {a.converged === false ? <Badge kind="warn">not converged</Badge> : <Badge kind="ok">converged</Badge>}
      </p>
      <div className="table-wrap">
        <table className="data" data-testid={`${tid}-compare`}>
          <caption className="sr-only">Adjusted and sequential H_ccs_rcs</caption>
          <thead><tr><th>H_ccs_rcs</th><th>tx [mm]</th><th>ty [mm]</th><th>tz [mm]</th><th>rx [deg]</th><th>ry [deg]</th><th>rz [deg]</th></tr></thead>
          <tbody>
            <tr data-testid={`${tid}-adj`}><td>adjusted</td>{ta.map((v, i) => <td key={i}>{fmt(v, 3)}</td>)}{ra.map((v, i) => <td key={`r${i}`}>{fmt(v, 4)}</td>)}</tr>
            <tr data-testid={`${tid}-seq`}><td>sequential</td>{ts.map((v, i) => <td key={i}>{fmt(v, 3)}</td>)}{rs.map((v, i) => <td key={`r${i}`}>{fmt(v, 4)}</td>)}</tr>
            <tr data-testid={`${tid}-diff`}><td>adjusted − sequential</td>{dt.map((v, i) => <td key={i}>{fmt(v, 3)}</td>)}<td colSpan={3} className="left">|Δt| <span data-testid={`${tid}-diff-t`}>{fmt(dtn, 3)}</span> mm, rotation <span data-testid={`${tid}-diff-r`}>{fmt(drn, 4)}</span>°</td></tr>
          </tbody>
        </table>
      </div>
      <p className="hint">Rotations as rotation vectors (axis · angle); translation = the translation column of H_ccs_rcs (the robot origin in CCS).</p>

      <h3>Standard deviations (1 σ)</h3>
      {sg ? (
        <div className="table-wrap">
          <table className="data" data-testid={`${tid}-sigmas`}>
            <thead><tr><th>σ</th><th>x</th><th>y</th><th>z</th><th>U (k = 2) x</th><th>y</th><th>z</th></tr></thead>
            <tbody>
              <tr data-testid={`${tid}-sigma-t`}><td>H_ccs_rcs translation [mm], CCS axes</td>{sg.translation_mm.map((v, i) => <td key={i} data-testid={`${tid}-sigma-t${'xyz'[i]}`}>{fmt(v, 3)}</td>)}{sg.translation_mm.map((v, i) => <td key={`u${i}`} data-testid={`${tid}-u2-t${'xyz'[i]}`}>{fmt(2 * v, 3)}</td>)}</tr>
              <tr data-testid={`${tid}-sigma-r`}><td>H_ccs_rcs rotation [deg], CCS axes</td>{sg.rotation_deg.map((v, i) => <td key={i} data-testid={`${tid}-sigma-r${'xyz'[i]}`}>{fmt(v, 4)}</td>)}{sg.rotation_deg.map((v, i) => <td key={`u${i}`}>{fmt(2 * v, 4)}</td>)}</tr>
              {sgInv && <tr><td>H_rcs_ccs translation [mm] (camera centre), RCS axes</td>{sgInv.translation_mm.map((v, i) => <td key={i}>{fmt(v, 3)}</td>)}{sgInv.translation_mm.map((v, i) => <td key={`u${i}`}>{fmt(2 * v, 3)}</td>)}</tr>}
              {sgInv && <tr><td>H_rcs_ccs rotation [deg], RCS axes</td>{sgInv.rotation_deg.map((v, i) => <td key={i}>{fmt(v, 4)}</td>)}{sgInv.rotation_deg.map((v, i) => <td key={`u${i}`}>{fmt(2 * v, 4)}</td>)}</tr>}
            </tbody>
          </table>
        </div>
      ) : <p className="muted">No sigmas in the result.</p>}
      <p className="hint">Rotation σ about the axes of the frame named (left perturbation R = Exp(r)·R̂); U = 2 σ is the expanded uncertainty (about 95 %); the covariance is not scaled by the variance factor.</p>
      <SigmaCovers adjusted={a} testid={`${tid}-covers`} />

      {a.plate_scale && Object.keys(a.plate_scale).length > 0 && (
        <PlateScaleTable scales={a.plate_scale} checks={props.checks ?? a.checks ?? []} testid={`${tid}-plate-scale`} />
      )}

      {a.budget && a.budget.groups.length > 0 && (
        <>
          <h3>Error budget</h3>
          <BudgetTable budget={a.budget} testid={`${tid}-budget`} />
          <BudgetChart budget={a.budget} testid={`${tid}-budget-chart`} />
        </>
      )}

      <h3>Outliers</h3>
      {outliers.length ? (
        <ul className="outliers" data-testid={`${tid}-outliers`}>
          {outliers.map((o, i) => (
            <li key={i} data-testid={`${tid}-outlier-${i}`}><Badge kind="warn">{o.kind}</Badge> {o.message ?? outlierName(o)}</li>
          ))}
        </ul>
      ) : <Msg kind="ok" testid={`${tid}-no-outliers`}>No observation was flagged.</Msg>}
    </div>
  );
}

/** What the sigma includes (random noise and the systematic terms), the defaults it used and the
 * budget's dominant term with the action that cuts it. */
function SigmaCovers(props: { adjusted: Adjusted; testid: string }) {
  const a = props.adjusted;
  const sys = (a.covariance?.terms ?? []).filter((t) => t.startsWith('systematic')).map((t) => t.replace(/^systematic: /, ''));
  const defaults = a.uncertainty_inputs?.defaults_used ?? [];
  const advice = a.budget?.advice?.text;
  return (
    <div data-testid={props.testid}>
      {a.covariance?.includes_systematic && sys.length > 0
        ? <p data-testid={`${props.testid}-terms`}>The σ includes the random measurement noise and the systematic terms: {sys.join(', ')}.</p>
        : <Msg kind="warn" testid={`${props.testid}-random-only`}>The σ covers the random measurement noise only: systematic errors (print scale, floor tilt, camera intrinsics) are not included.</Msg>}
      {defaults.length > 0 && <p className="hint" data-testid={`${props.testid}-defaults`}>Documented defaults used for: {defaults.join(', ')}.</p>}
      {advice && <p data-testid={`${props.testid}-advice`}><strong>What cuts it:</strong> {advice}.</p>}
    </div>
  );
}

const SCALE_CHECK = 'plates.print_scale';

/** A factor as percent off 1 with its sign ("+0.350 %", "−0.370 %"). */
export function scalePercent(f: number | null | undefined, digits = 3): string {
  if (f === null || f === undefined || !Number.isFinite(f)) return '—';
  const v = 100 * (f - 1);
  const s = fmt(v, digits);
  return `${Number(v.toFixed(digits)) > 0 ? '+' : ''}${s} %`;
}

/** z of an estimated factor against its prior (nominal or measured), or null. */
export function scaleZ(b: PlateScale): number | null {
  return b.observable && b.sigma ? (b.estimate - b.prior) / b.sigma : null;
}

/** One row per plate: the print scale off nominal, its σ, estimated or held (and the σ the data
 * would have given), z against the prior; a plate named by a warning `plates.print_scale` check
 * gets the badge and the check's message. */
export function PlateScaleTable(props: { scales: Record<string, PlateScale>; checks: Check[]; testid: string }) {
  const t = props.testid;
  const flagged = (p: string, b: PlateScale) => props.checks.find((c) => c.id === SCALE_CHECK && c.status !== 'pass'
    && c.field === (b.field ?? `plate_scale.${p}`));
  return (
    <>
      <h3>Print scale of the plates</h3>
      <div className="table-wrap">
        <table className="data plate-scale" data-testid={t}>
          <caption className="sr-only">Print scale of the plates</caption>
          <thead>
            <tr>
              <th scope="col">plate</th>
              <th scope="col">size off nominal [%]</th>
              <th scope="col">1 σ [%]</th>
              <th scope="col">z vs prior [σ]</th>
              <th scope="col" className="left">status</th>
              <th scope="col" className="left">check</th>
            </tr>
          </thead>
          <tbody>
            {Object.entries(props.scales).map(([p, b]) => {
              const c = flagged(p, b);
              const z = scaleZ(b);
              return (
                <tr key={p} data-testid={`${t}-${p}`} data-observable={b.observable ? 'true' : 'false'}>
                  <th scope="row">{p}</th>
                  <td className="nowrap" data-testid={`${t}-${p}-pct`}>{scalePercent(b.estimate)}</td>
                  <td className="nowrap" data-testid={`${t}-${p}-sigma`}>{b.sigma ? `± ${fmt(100 * b.sigma, 3)} %` : '—'}</td>
                  <td className="nowrap" data-testid={`${t}-${p}-z`}>{z === null ? '—' : fmt(z, 1)}</td>
                  <td className="left" data-testid={`${t}-${p}-status`}>
                    {b.observable ? 'estimated' : `held at ${b.source} size`}
                    {!b.observable && b.held && <span className="small muted" data-testid={`${t}-${p}-held`}> ({HELD_REASON[b.held] ?? b.held})</span>}
                    {b.observable && b.source === 'measured' && <><br /><span className="small muted">prior: the measured {scalePercent(b.prior)}</span></>}
                    {!b.observable && <><br /><span className="small muted" data-testid={`${t}-${p}-would-be`}>σ if estimated: {b.sigma_if_estimated ? `${fmt(100 * b.sigma_if_estimated, 3)} %` : '—'}</span></>}
                  </td>
                  <td className="left check-msg" data-testid={`${t}-${p}-check`}>
                    {c ? <><Badge kind={c.status === 'fail' ? 'bad' : 'warn'} testid={`${t}-${p}-badge`}>{c.status}</Badge> <span data-testid={`${t}-${p}-message`}>{c.message}</span></> : '—'}
                  </td>
                </tr>
              );
            })}
          </tbody>
        </table>
      </div>
      <p className="hint">Factor printed / nominal size as percent off the nominal size (+: printed large). z = (estimate − prior) / σ against the nominal or measured size the plate was weighed against. A held plate keeps its nominal or measured size (settings.plate_scale = nominal, or the data cannot tell).</p>
    </>
  );
}

function outlierName(o: Record<string, unknown>): string {
  return ['image', 'plate', 'corner_id', 'nest', 'capture'].filter((k) => o[k] !== undefined).map((k) => `${k.replace('_', ' ')} ${String(o[k])}`).join(', ');
}

/** σ per group and axis (square root of its variance share) and the share in %. */
export function BudgetTable(props: { budget: Budget; testid: string; frame?: 'H_ccs_rcs' | 'H_rcs_ccs' }) {
  const frame = props.frame ?? 'H_ccs_rcs';
  const groups = props.budget.groups;
  const names = groups.map((g) => g.group);
  const total = AXES6.map((_, i) => Math.sqrt(groups.reduce((s, g) => s + (g[frame]?.sigma[i] ?? 0) ** 2, 0)));
  return (
    <div className="table-wrap">
      <table className="data" data-testid={props.testid}>
        <thead><tr><th>group</th>{AXIS_LABEL.map((l) => <th key={l}>σ {l}</th>)}</tr></thead>
        <tbody>
          {groups.map((g, k) => (
            <tr key={g.group} data-testid={`${props.testid}-row-${k}`}>
              <td><span className="budget-legend" style={{ display: 'inline' }}><span className="sw" style={{ background: budgetColour(g.group, k, names) }} /></span>{g.group}{g.kind === 'systematic' ? ' (systematic)' : ''}</td>
              {AXES6.map((_, i) => (
                <td key={i} title={`${pct(g[frame]?.variance_fraction[i], 1)} of the variance`}>
                  {fmt(g[frame]?.sigma[i], i < 3 ? 4 : 3)}<br /><span className="small muted">{pct(g[frame]?.variance_fraction[i], 0)}</span>
                </td>
              ))}
            </tr>
          ))}
          <tr data-testid={`${props.testid}-total`}><th>total</th>{total.map((v, i) => <th key={i}>{fmt(v, i < 3 ? 4 : 3)}</th>)}</tr>
        </tbody>
      </table>
    </div>
  );
}

/** Stacked horizontal bars: per axis, each group's share of the variance (adds up to 100 %). */
export function BudgetChart(props: { budget: Budget; testid: string; frame?: 'H_ccs_rcs' | 'H_rcs_ccs' }) {
  const frame = props.frame ?? 'H_ccs_rcs';
  const groups = props.budget.groups;
  const names = groups.map((g) => g.group);
  const L = 78;
  const W = 640;
  const barW = W - L - 16;
  const rowH = 30;
  const top = 8;
  const H = top + AXES6.length * rowH + 30;
  return (
    <figure style={{ margin: 0 }}>
      <svg className="budget-chart" viewBox={`0 0 ${W} ${H}`} role="img" aria-label="Error budget: share of the variance per group and axis" data-testid={props.testid}>
        {AXES6.map((ax, i) => {
          let x = L;
          const y = top + i * rowH;
          const sum = groups.reduce((s, g) => s + Math.max(0, g[frame]?.variance_fraction[i] ?? 0), 0) || 1;
          return (
            <g key={ax} data-testid={`${props.testid}-axis-${ax}`}>
              <text x={L - 8} y={y + rowH / 2 + 4} textAnchor="end" fontSize={13} fill="#15202b">{AXIS_LABEL[i].split(' ')[0]}</text>
              {groups.map((g, k) => {
                const f = Math.max(0, g[frame]?.variance_fraction[i] ?? 0) / sum;
                const w = f * barW;
                const r = (
                  <rect key={g.group} x={x} y={y + 3} width={Math.max(0, w)} height={rowH - 6} fill={budgetColour(g.group, k, names)} data-testid={`${props.testid}-seg-${ax}-${k}`} data-fraction={f.toFixed(4)}>
                    <title>{`${g.group}, ${ax}: ${pct(f, 1)} of the variance (σ ${fmt(g[frame]?.sigma[i], i < 3 ? 4 : 3)} ${i < 3 ? 'deg' : 'mm'})`}</title>
                  </rect>
                );
                x += w;
                return r;
              })}
            </g>
          );
        })}
        {[0, 0.25, 0.5, 0.75, 1].map((f) => (
          <g key={f}>
            <line x1={L + f * barW} x2={L + f * barW} y1={top} y2={top + AXES6.length * rowH} stroke="#fff" strokeOpacity={0.6} />
            <text x={L + f * barW} y={H - 10} fontSize={11} textAnchor="middle" fill="#5b6775">{Math.round(f * 100)} %</text>
          </g>
        ))}
      </svg>
      <figcaption className="budget-legend">
        {groups.map((g, k) => <span key={g.group}><span className="sw" style={{ background: budgetColour(g.group, k, names) }} />{g.group}</span>)}
      </figcaption>
    </figure>
  );
}

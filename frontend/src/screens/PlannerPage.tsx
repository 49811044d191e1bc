/** Chain-design planner: describe 2–4 candidate set-ups side by side, get the predicted sigma of
 * H_ccs_rcs (covariance propagation of the joint adjustment, optional Monte Carlo), its budget
 * and a recommendation (POST /api/plan). */
import { useRef, useState } from 'react';
import { messageOf } from '../api/client';
import { Badge, Card, Msg, TextField } from '../components/ui';
import { parseNumber } from '../lib/units';
import { BudgetChart, BudgetTable } from '../results/Adjustment';
import { resultsApi, type PlanDesignIn, type PlanOut } from '../results/api';
import { fmt } from '../results/format';
import '../results/results.css';

type Template = 'A' | 'B' | 'custom';
interface CandDraft { name: string; template: Template; intermediate: string; span: string; images: string; captures: string; mc: string }

const MAX_MC = 50;
const TEMPLATE_PLATES: Record<'A' | 'B', number> = { A: 1, B: 2 };

function draft(template: Template, name: string): CandDraft {
  return { name, template, intermediate: template === 'B' ? '2' : '1', span: '900', images: '2', captures: '3', mc: '0' };
}

function intIn(text: string, lo: number, hi: number): number | null {
  const v = parseNumber(text);
  return v !== null && Number.isInteger(v) && v >= lo && v <= hi ? v : null;
}

/** The API design of a candidate, or the first problem with it. */
export function candidateDesign(c: CandDraft, k: number): { design?: PlanDesignIn; problem?: string } {
  const label = c.name.trim() || `candidate ${k + 1}`;
  const images = intIn(c.images, 1, 6);
  const captures = intIn(c.captures, 1, 12);
  const mc = intIn(c.mc, 0, MAX_MC);
  if (images === null) return { problem: `${label}: images per link must be a whole number 1–6` };
  if (captures === null) return { problem: `${label}: robot captures must be a whole number 1–12` };
  if (mc === null) return { problem: `${label}: Monte Carlo runs must be a whole number 0–${MAX_MC}` };
  const d: PlanDesignIn = { name: label, images_per_link: images, captures, monte_carlo: mc };
  if (c.template === 'custom') {
    const n = intIn(c.intermediate, 0, 4);
    const span = parseNumber(c.span);
    if (n === null) return { problem: `${label}: intermediate plates must be a whole number 0–4` };
    if (span === null || span < 100 || span > 10000) return { problem: `${label}: the span must be 100–10000 mm` };
    d.n_intermediate = n;
    d.span_mm = span;
  } else {
    d.scene = c.template;
  }
  return { design: d };
}

export function PlannerPage() {
  const [cands, setCands] = useState<CandDraft[]>([draft('A', 'Scene A'), draft('B', 'Scene B')]);
  const [scale, setScale] = useState('1');
  const [cornerSigma, setCornerSigma] = useState('0.1');
  const [out, setOut] = useState<PlanOut | null>(null);
  const [error, setError] = useState<string | null>(null);
  const [busy, setBusy] = useState(false);
  const abort = useRef<AbortController | null>(null);
  const set = (k: number, p: Partial<CandDraft>) => setCands((cs) => cs.map((c, i) => (i === k ? { ...c, ...p } : c)));
  const built = cands.map(candidateDesign);
  const problems = built.filter((b) => b.problem).map((b) => b.problem!);
  const sc = parseNumber(scale);
  const cs = parseNumber(cornerSigma);
  if (sc === null || sc < 0.05 || sc > 1) problems.push('the image scale must be 0.05–1');
  if (cs === null || cs <= 0 || cs > 10) problems.push('the corner σ must be above 0 and at most 10 px');
  const totalMc = built.reduce((s, b) => s + (b.design?.monte_carlo ?? 0), 0);
  if (totalMc > 100) problems.push(`at most 100 Monte Carlo runs in all (asked ${totalMc})`);

  const run = async () => {
    abort.current?.abort();
    const ac = new AbortController();
    abort.current = ac;
    setBusy(true);
    setError(null);
    try {
      const r = await resultsApi.plan({ scale: sc!, corner_sigma_px: cs!, candidates: built.map((b) => b.design!) }, ac.signal);
      setOut(r);
    } catch (e) {
      if ((e as Error).name !== 'AbortError') setError(messageOf(e));
    } finally {
      if (abort.current === ac) setBusy(false);
    }
  };

  const sigT = out?.candidates.map((c) => c.sigma_translation_mm) ?? [];
  const best = sigT.length ? sigT.indexOf(Math.min(...sigT)) : -1;
  const worst = sigT.length > 1 ? sigT.indexOf(Math.max(...sigT)) : -1;
  return (
    <div data-testid="screen-planner">
      <div className="subnav"><a className="btn" href="#/">← Calibrations</a><a className="btn" href="#/studies">Studies</a></div>
      <h1>Chain-design planner</h1>
      <p className="hint">Describe candidate set-ups and compare the predicted uncertainty of H_ccs_rcs before you print plates and book the tracker. Prediction by covariance propagation of the joint adjustment on simulated observations (corner σ {fmt(cs, 2)} px, tracker per the Leica AT901 specification); Monte Carlo repeats them with noise.</p>
      <Card title="Candidates" testid="plan-form" actions={cands.length < 4 && <button type="button" className="btn" data-testid="plan-add" onClick={() => setCands((c) => [...c, draft('A', `candidate ${c.length + 1}`)])}>Add a candidate</button>}>
        <div className="candidates">
          {cands.map((c, k) => (
            <fieldset className="candidate fieldset" key={k} data-testid={`plan-cand-${k}`}>
              <legend>Candidate {k + 1}</legend>
              <TextField label="Name" value={c.name} onChange={(v) => set(k, { name: v })} testid={`plan-cand-${k}-name`} />
              <label className="field">
                <span className="lbl">Layout</span>
                <select value={c.template} data-testid={`plan-cand-${k}-template`} onChange={(e) => { const t = e.target.value as Template; set(k, { template: t, intermediate: t === 'custom' ? c.intermediate : String(TEMPLATE_PLATES[t]) }); }}>
                  <option value="A">Scene A (paper: P0 → P1 → P2)</option>
                  <option value="B">Scene B (paper: longer chain)</option>
                  <option value="custom">Custom straight chain</option>
                </select>
              </label>
              <TextField label="Intermediate plates" numeric value={c.template === 'custom' ? c.intermediate : String(TEMPLATE_PLATES[c.template])} disabled={c.template !== 'custom'}
                onChange={(v) => set(k, { intermediate: v })} testid={`plan-cand-${k}-intermediate`} hint={c.template === 'custom' ? '0–4' : 'fixed by the scene'} />
              {c.template === 'custom' && <TextField label="Span P0 → observed plate [mm]" numeric value={c.span} onChange={(v) => set(k, { span: v })} testid={`plan-cand-${k}-span`} />}
              <TextField label="Images per link" numeric value={c.images} onChange={(v) => set(k, { images: v })} testid={`plan-cand-${k}-images`} hint="1–6" />
              <TextField label="Robot captures" numeric value={c.captures} onChange={(v) => set(k, { captures: v })} testid={`plan-cand-${k}-captures`} hint="1–12" />
              <TextField label="Monte Carlo runs" numeric value={c.mc} onChange={(v) => set(k, { mc: v })} testid={`plan-cand-${k}-mc`} hint={`0–${MAX_MC}; each takes ~0.5 s`} />
              {cands.length > 2 && <button type="button" className="btn danger" data-testid={`plan-cand-${k}-remove`} onClick={() => setCands((cs2) => cs2.filter((_, i) => i !== k))}>Remove</button>}
            </fieldset>
          ))}
        </div>
        <div className="row" style={{ marginTop: '0.6rem' }}>
          <TextField label="Image scale (both cameras)" numeric value={scale} onChange={setScale} testid="plan-scale" width="12rem" />
          <TextField label="Corner σ [px]" numeric value={cornerSigma} onChange={setCornerSigma} testid="plan-corner-sigma" width="10rem" />
          <span className="spacer" />
          <button type="button" className="btn primary" disabled={busy || problems.length > 0} data-testid="plan-run" onClick={run}>{busy ? 'Predicting…' : 'Predict'}</button>
        </div>
        {problems.length > 0 && <Msg kind="warn" testid="plan-problems">{problems.join('; ')}</Msg>}
        {error && <Msg kind="error" testid="plan-error">{error}</Msg>}
      </Card>

      {out && (
        <>
          <Card title="Recommendation" testid="plan-recommendation-card">
            <p className="recommendation" data-testid="plan-recommendation">{out.recommendation}</p>
          </Card>
          <Card title="Predicted σ of H_ccs_rcs" testid="plan-results">
            <div className="table-wrap">
              <table className="data" data-testid="plan-table">
                <thead><tr><th>candidate</th><th>links</th><th>σ tx</th><th>σ ty</th><th>σ tz</th><th>σ t [mm]</th><th>σ rx</th><th>σ ry</th><th>σ rz</th><th>σ r [deg]</th><th className="left">largest share</th></tr></thead>
                <tbody>
                  {out.candidates.map((c, k) => (
                    <tr key={k} data-testid={`plan-row-${k}`} data-sigma-t={c.sigma_translation_mm} data-sigma-r={c.sigma_rotation_deg}>
                      <td>{c.name} {k === best && <Badge kind="ok" testid={`plan-best-${k}`}>best</Badge>}{k === worst && k !== best && <Badge kind="bad" testid={`plan-worst-${k}`}>worst</Badge>}</td>
                      <td>{c.n_links}</td>
                      {c.predicted.sigmas.translation_mm.map((v, i) => <td key={`t${i}`}>{fmt(v, 3)}</td>)}
                      <td data-testid={`plan-row-${k}-sigma-t`}><strong>{fmt(c.sigma_translation_mm, 3)}</strong></td>
                      {c.predicted.sigmas.rotation_deg.map((v, i) => <td key={`r${i}`}>{fmt(v, 4)}</td>)}
                      <td data-testid={`plan-row-${k}-sigma-r`}><strong>{fmt(c.sigma_rotation_deg, 4)}</strong></td>
                      <td className="left small">{c.dominant_group ?? '—'}</td>
                    </tr>
                  ))}
                </tbody>
              </table>
            </div>
            <p className="hint">Translation σ in mm, rotation σ in degrees, per CCS axis; σ t and σ r are the root sum of squares of the three axes.</p>
            {out.candidates.some((c) => c.monte_carlo) && (
              <div className="table-wrap">
                <table className="data" data-testid="plan-mc">
                  <thead><tr><th>Monte Carlo</th><th>runs</th><th>adjusted σ t [mm]</th><th>sequential σ t [mm]</th><th>adjusted σ r [deg]</th><th>95 % coverage</th></tr></thead>
                  <tbody>
                    {out.candidates.map((c, k) => c.monte_carlo ? (
                      <tr key={k}><td>{c.name}</td><td>{String(c.monte_carlo.n)}</td><td>{fmt(c.mc_sigma_translation_mm, 3)}</td><td>{fmt(c.mc_sequential_translation_mm, 3)}</td><td>{fmt(c.mc_sigma_rotation_deg, 4)}</td><td>{fmt(100 * Number(c.monte_carlo.coverage_95), 0)} %</td></tr>
                    ) : null)}
                  </tbody>
                </table>
              </div>
            )}
          </Card>
          <div className="grid two">
            {out.candidates.map((c, k) => (
              <Card key={k} title={`Budget: ${c.name}`} testid={`plan-budget-${k}`}>
                <BudgetChart budget={c.predicted.budget as never} testid={`plan-budget-${k}-chart`} />
                <details>
                  <summary style={{ minHeight: 44, display: 'flex', alignItems: 'center', cursor: 'pointer' }}>σ per group and axis</summary>
                  <BudgetTable budget={c.predicted.budget as never} testid={`plan-budget-${k}-table`} />
                </details>
              </Card>
            ))}
          </div>
        </>
      )}
    </div>
  );
}

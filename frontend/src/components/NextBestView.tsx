/** Next-best-view guidance while capturing: the top suggestion of GET /api/sessions/{id}/next-best
 * with its predicted gain ("σ_t 2.1 → 1.3 mm"), a small top view of the set-up with the suggested
 * camera or robot position, and "Target reached: you can stop" once both sigmas are at or below
 * the target (then the best evaluation shot, if the session has an evaluation). A nest stereo
 * image is labelled as such; an evaluation shot says what it buys instead of a gain (it does not
 * enter the adjustment). It reloads whenever the session's newest result or its number of images changes
 * (the wizard re-reads the session after each upload and run), without a page reload. */
import { useEffect, useState } from 'react';
import { request, messageOf } from '../api/client';
import type { components } from '../api/schema';
import { useWizard } from '../state/context';
import { Card, Msg } from './ui';

type S = components['schemas'];
export type NextBest = S['NextBestOut'];
export type Candidate = S['CandidateOut'];
type Kind = Candidate['kind'];

export function fetchNextBest(sessionId: string | number) {
  return request<NextBest>(`/api/sessions/${encodeURIComponent(String(sessionId))}/next-best`);
}

/** What a suggestion of each kind is called beside its instruction. */
export const KIND_LABEL: Record<Kind, string> = {
  chain_image: 'Best chain image:', capture: 'Best capture:', nest_stereo: 'Best nest stereo image:',
  shot: 'Evaluation shot:',
};

/** The effect of a suggestion: the predicted gain, or for an evaluation shot (it does not enter
 * the adjustment, the sigma stays) what it buys. */
export function effectText(nb: NextBest, pick: Candidate): string {
  return pick.kind === 'shot' && pick.buys ? pick.buys : gainText(nb.current, pick.predicted_sigma);
}

/** "σ_t 2.1 → 1.3 mm, σ_r 0.070 → 0.031°" */
export function gainText(now: NextBest['current'], then: Candidate['predicted_sigma']): string {
  return `σ_t ${now.translation_mm.toFixed(2)} → ${then.translation_mm.toFixed(2)} mm, ` +
    `σ_r ${now.rotation_deg.toFixed(3)} → ${then.rotation_deg.toFixed(3)}°`;
}

type XY = [number, number];

/** Plan view (TCS x, y) of the plates, the existing cameras and the suggestion. */
export function TopView(props: { nb: NextBest; pick: Candidate; testid?: string }) {
  const { nb, pick } = props;
  const tv = nb.top_view as {
    plates: { name: string; centre_tcs: number[] }[];
    chain_images: { position_tcs: number[] }[];
    captures: { position_tcs: number[] }[];
  };
  const xy = (p: number[]): XY => [p[0], p[1]];
  const pts: XY[] = [...tv.plates.map((p) => xy(p.centre_tcs)), ...tv.chain_images.map((c) => xy(c.position_tcs)),
    ...tv.captures.map((c) => xy(c.position_tcs)), xy(pick.position_tcs)];
  const xs = pts.map((p) => p[0]);
  const ys = pts.map((p) => p[1]);
  const span = Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys), 500);
  const cx = (Math.max(...xs) + Math.min(...xs)) / 2;
  const cy = (Math.max(...ys) + Math.min(...ys)) / 2;
  const W = 220;
  const k = (W - 70) / span; // room for the labels at the edges
  // x to the right, y up (a plan view seen from above)
  const at = (p: number[]): XY => [W / 2 + (p[0] - cx) * k, W / 2 - (p[1] - cy) * k];
  const [sx, sy] = at(pick.position_tcs);
  const [lx, ly] = at(pick.look_at_tcs);
  return (
    <svg viewBox={`0 0 ${W} ${W}`} width={W} height={W} role="img" data-testid={props.testid}
      aria-label="Top view of the set-up with the suggested position" style={{ background: '#f6f7f9', borderRadius: 6, flex: 'none' }}>
      {tv.plates.map((p) => {
        const [x, y] = at(p.centre_tcs);
        return (
          <g key={p.name}>
            <rect x={x - 5} y={y - 5} width={10} height={10} fill="#44546a" />
            <text x={x + 7} y={y + 4} fontSize={10} fill="#44546a">{p.name}</text>
          </g>
        );
      })}
      {tv.chain_images.map((c, i) => {
        const [x, y] = at(c.position_tcs);
        return <circle key={`c${i}`} cx={x} cy={y} r={3.5} fill="#8a94a6" />;
      })}
      {tv.captures.map((c, i) => {
        const [x, y] = at(c.position_tcs);
        return <path key={`r${i}`} d={`M${x},${y - 5} l4.5,8 l-9,0 z`} fill="#8a94a6" />;
      })}
      <line x1={sx} y1={sy} x2={lx} y2={ly} stroke="#1d5fd1" strokeWidth={1.5} strokeDasharray="4 3" />
      <circle cx={sx} cy={sy} r={7} fill="none" stroke="#1d5fd1" strokeWidth={2.5} data-testid={props.testid && `${props.testid}-pick`} />
      <text x={6} y={W - 6} fontSize={9} fill="#6b7280">● chain camera ▲ robot ◯ suggested</text>
    </svg>
  );
}

function Suggestion(props: { nb: NextBest; pick: Candidate; label: string; testid: string }) {
  const { nb, pick } = props;
  return (
    <div className="row" style={{ gap: '0.75rem', alignItems: 'flex-start', flexWrap: 'wrap', marginTop: '0.5rem' }} data-testid={props.testid}>
      <TopView nb={nb} pick={pick} testid={`${props.testid}-topview`} />
      <div style={{ flex: '1 1 14rem', minWidth: 0 }}>
        <p style={{ margin: '0 0 0.3rem' }}><strong>{props.label}</strong> {pick.instruction}</p>
        <p style={{ margin: 0 }} data-testid={`${props.testid}-gain`}>{effectText(nb, pick)}</p>
      </div>
    </div>
  );
}

/** The guidance card of a capture step; ``prefer`` also shows the best suggestion of that kind. */
export function NextBestView(props: { prefer?: Kind }) {
  const { state, detail } = useWizard();
  const sid = state.sessionId;
  const [nb, setNb] = useState<NextBest | null>(null);
  const [error, setError] = useState<string | null>(null);
  const rid = detail?.latest_result_id ?? null;
  const images = `${detail?.n_chain ?? 0}/${detail?.n_captures ?? 0}`;
  useEffect(() => {
    let live = true;
    if (!sid || rid === null) {
      setNb(null);
      return;
    }
    fetchNextBest(sid).then((r) => {
      if (live) { setNb(r); setError(null); }
    }, (e) => {
      if (live) { setNb(null); setError(messageOf(e)); }
    });
    return () => { live = false; };
  }, [sid, rid, images]);
  if (!sid || state.readOnly) return null;
  if (rid === null) {
    return (
      <Card title="Next best image" testid="next-best">
        <p className="hint" data-testid="next-best-none">Run the calibration once: the suggestions come from its result.</p>
      </Card>
    );
  }
  const pending = nb ? nb.pending.chain_images + nb.pending.captures : 0;
  const top = nb?.candidates[0];
  const mine = props.prefer && nb ? nb.candidates.find((c) => c.kind === props.prefer) : undefined;
  const shot = nb?.candidates.find((c) => c.kind === 'shot');
  return (
    <Card title="Next best image" testid="next-best">
      {error && <Msg kind="warn" testid="next-best-error">{error}</Msg>}
      {!nb && !error && <p className="muted">Working out the next best image…</p>}
      {nb && (
        <>
          <p className="hint" data-testid="next-best-current">
            Now σ_t {nb.current.translation_mm.toFixed(2)} mm, σ_r {nb.current.rotation_deg.toFixed(3)}°;
            target {nb.target.translation_mm} mm, {nb.target.rotation_deg}° ({nb.target.source}).
          </p>
          {nb.current.reached && <Msg kind="ok" testid="next-best-reached">Target reached: you can stop.</Msg>}
          {pending > 0 && (
            <Msg kind="info" testid="next-best-pending">
              {pending} new image{pending === 1 ? '' : 's'} since the last run: run the calibration to update the suggestion.
            </Msg>
          )}
          {!nb.current.reached && top && <Suggestion nb={nb} pick={top} label="Next:" testid="next-best-top" />}
          {!nb.current.reached && mine && mine !== top && (
            <Suggestion nb={nb} pick={mine} label={KIND_LABEL[mine.kind]} testid="next-best-step" />
          )}
          {nb.current.reached && shot && (
            <Suggestion nb={nb} pick={shot} label="To test it further:" testid="next-best-shot" />
          )}
          {!nb.current.reached && !top && <p className="muted" data-testid="next-best-empty">No further image the cameras could see was found.</p>}
        </>
      )}
    </Card>
  );
}

/** Small SVG drawings: the chain of plates as a graph, the offset scatter plot, the progress bar. */
import { plateColour } from '../lib/plates';
import { fmt } from '../lib/units';

export type LinkStatus = 'ok' | 'weak' | 'bad' | 'empty';

export function ChainGraph(props: {
  order: string[];
  links: { plates: [string, string]; status: LinkStatus; label?: string; count?: number }[];
  camera?: string;
  testid: string;
}) {
  const n = props.order.length;
  const gap = 150;
  const W = Math.max(260, 60 + (n - 1) * gap + 140);
  const H = 120;
  const x = (i: number) => 50 + i * gap;
  const y = 60;
  const stroke: Record<LinkStatus, string> = { ok: '#1d7a34', weak: '#c77700', bad: '#b3261e', empty: '#9aa5b1' };
  return (
    <svg className="chain-graph" viewBox={`0 0 ${W} ${H}`} role="img" aria-label={`Chain ${props.order.join(' → ')} → robot camera`} data-testid={props.testid}>
      {props.links.map((l, i) => {
        const a = props.order.indexOf(l.plates[0]);
        const b = props.order.indexOf(l.plates[1]);
        if (a < 0 || b < 0) return null;
        return (
          <g key={i} data-testid={`${props.testid}-link-${i}`} data-status={l.status} data-count={l.count}>
            <line x1={x(a) + 24} y1={y} x2={x(b) - 24} y2={y} stroke={stroke[l.status]} strokeWidth={4} strokeDasharray={l.status === 'empty' ? '8 6' : undefined} />
            <text x={(x(a) + x(b)) / 2} y={y - 14} textAnchor="middle" fontSize={13} fill={stroke[l.status]}>
              {l.label ?? `image ${i + 1}`}
            </text>
          </g>
        );
      })}
      {props.order.map((p, i) => (
        <g key={p}>
          <circle cx={x(i)} cy={y} r={22} fill={plateColour(p, props.order)} />
          <text x={x(i)} y={y + 5} textAnchor="middle" fontSize={15} fontWeight={700} fill="#fff">{p}</text>
          <text x={x(i)} y={y + 42} textAnchor="middle" fontSize={12} fill="#5b6775">
            {i === 0 ? 'reference' : i === n - 1 ? 'observed' : 'intermediate'}
          </text>
        </g>
      ))}
      <g>
        <line x1={x(n - 1) + 24} y1={y} x2={x(n - 1) + 84} y2={y} stroke="#5b6775" strokeWidth={2} strokeDasharray="4 4" />
        <rect x={x(n - 1) + 86} y={y - 16} width={48} height={32} rx={6} fill="#1f3a5f" />
        <text x={x(n - 1) + 110} y={y + 5} textAnchor="middle" fontSize={12} fill="#fff">CCS</text>
        <text x={x(n - 1) + 110} y={y + 42} textAnchor="middle" fontSize={12} fill="#5b6775">{props.camera ?? 'robot cam'}</text>
      </g>
    </svg>
  );
}

/** Image offsets (dx, dy) [px] of the projected reference point to the tapped one. */
export function OffsetScatter(props: { points: { dx: number; dy: number; label: string }[]; testid: string }) {
  const S = 320;
  const m = 36;
  const maxAbs = Math.max(1, ...props.points.flatMap((p) => [Math.abs(p.dx), Math.abs(p.dy)]));
  // A "nice" axis limit.
  const nice = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000].find((v) => v >= maxAbs * 1.1) ?? maxAbs * 1.1;
  const sc = (S / 2 - m) / nice;
  const c = S / 2;
  return (
    <svg className="scatter" viewBox={`0 0 ${S} ${S}`} role="img" aria-label="Offset scatter plot of e_px (dx, dy) per shot" data-testid={props.testid}>
      <rect x={m} y={m} width={S - 2 * m} height={S - 2 * m} fill="#fafbfc" stroke="#d5dbe2" />
      {[-1, -0.5, 0.5, 1].map((f) => (
        <g key={f} stroke="#e6e9ed">
          <line x1={c + f * nice * sc} y1={m} x2={c + f * nice * sc} y2={S - m} />
          <line x1={m} y1={c + f * nice * sc} x2={S - m} y2={c + f * nice * sc} />
        </g>
      ))}
      <line x1={m} y1={c} x2={S - m} y2={c} stroke="#9aa5b1" />
      <line x1={c} y1={m} x2={c} y2={S - m} stroke="#9aa5b1" />
      <text x={S - m} y={S - m + 16} fontSize={11} textAnchor="end" fill="#5b6775">dx [px] (+{nice})</text>
      <text x={m - 4} y={m - 8} fontSize={11} fill="#5b6775">dy [px] (+{nice} down)</text>
      <text x={m} y={S - m + 16} fontSize={11} fill="#5b6775">−{nice}</text>
      {props.points.map((p, i) => (
        <g key={i} data-testid={`${props.testid}-pt-${i}`}>
          <circle cx={c + p.dx * sc} cy={c + p.dy * sc} r={5} fill="#1f5fd6" fillOpacity={0.75} stroke="#fff" />
          <title>{`${p.label}: dx ${fmt(p.dx, 2)} px, dy ${fmt(p.dy, 2)} px`}</title>
        </g>
      ))}
    </svg>
  );
}

export function ProgressBar(props: { value: number; label: string; testid: string }) {
  const pct = Math.round(Math.max(0, Math.min(1, props.value)) * 100);
  return (
    <div>
      <div className="progress" role="progressbar" aria-label={props.label} aria-valuemin={0} aria-valuemax={100} aria-valuenow={pct} data-testid={props.testid}>
        <div style={{ width: `${pct}%` }} />
      </div>
      <div className="small muted">{pct}% — {props.label}</div>
    </div>
  );
}

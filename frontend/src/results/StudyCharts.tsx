/** Study plots as interactive SVG: the deviation scatter (x, y, z of the H_ccs_rcs translations
 * about the group mean, CCS, three panels) and the offset scatter (reprojected ground truth minus the
 * measured image point, the sign of the metrics CSV, with the projected 1 cm and 4 cm circles). Tapping a point (the
 * nearest within reach of the finger) selects it; the page names its calibration and shot. */
import type { MouseEvent } from 'react';
import type { Circle, StudyGroupDoc } from './api';
import { GROUP_COLOURS, MARKERS, fmt, markerPath, niceLimit } from './format';
import './results.css';

export interface PickedPoint {
  kind: 'deviation' | 'offset';
  group: string;
  groupIndex: number;
  index: number;
  calibration: string;
  shot?: number;
  values: Record<string, number | undefined>;
}

interface Pt { x: number; y: number; gi: number; i: number }

/** Screen reach of a tap [CSS px]: a point within it is taken. */
const REACH = 28;

function pickNearest(e: MouseEvent<SVGSVGElement>, pts: Pt[], toSvg: (p: Pt) => [number, number], viewW: number): Pt | null {
  const t = e.target as Element;
  const hit = t.closest?.('[data-pt]');
  if (hit) {
    const [gi, i] = (hit.getAttribute('data-pt') ?? '').split(':').map(Number);
    const p = pts.find((q) => q.gi === gi && q.i === i);
    if (p) return p;
  }
  const svg = e.currentTarget;
  const r = svg.getBoundingClientRect();
  if (!r.width) return null;
  const s = viewW / r.width;
  const x = (e.clientX - r.left) * s;
  const y = (e.clientY - r.top) * s;
  let best: Pt | null = null;
  let bd = (REACH * s) ** 2;
  for (const p of pts) {
    const [px, py] = toSvg(p);
    const d = (px - x) ** 2 + (py - y) ** 2;
    if (d < bd) { bd = d; best = p; }
  }
  return best;
}

function Mark(props: { gi: number; i: number; x: number; y: number; selected: boolean; label: string; testid: string }) {
  const c = GROUP_COLOURS[props.gi % GROUP_COLOURS.length];
  return (
    <g className={`pt${props.selected ? ' sel' : ''}`} data-pt={`${props.gi}:${props.i}`} data-testid={props.testid}>
      <path className="mark" d={markerPath(MARKERS[props.gi % MARKERS.length], props.x, props.y, props.selected ? 6.5 : 5)} fill={c} fillOpacity={0.25} stroke={c} strokeWidth={1.6} />
      <title>{props.label}</title>
    </g>
  );
}

const PAIRS = [['x_mm', 'y_mm'], ['x_mm', 'z_mm'], ['y_mm', 'z_mm']] as const;

export function DeviationScatter(props: { groups: StudyGroupDoc[]; selected: PickedPoint | null; onPick: (p: PickedPoint) => void; testid: string }) {
  const S = 260;
  const m = 40;
  const all = props.groups.flatMap((g) => g.deviation_scatter.flatMap((p) => [Math.abs(p.x_mm), Math.abs(p.y_mm), Math.abs(p.z_mm)]));
  const lim = niceLimit(Math.max(1, ...all) * 1.1);
  const sc = (S / 2 - m / 2 - 8) / lim;
  const c = S / 2 + m / 4;
  const pts: Pt[] = props.groups.flatMap((g, gi) => g.deviation_scatter.map((_, i) => ({ x: 0, y: 0, gi, i })));
  const pick = (p: Pt) => {
    const g = props.groups[p.gi];
    const d = g.deviation_scatter[p.i];
    props.onPick({ kind: 'deviation', group: g.name, groupIndex: p.gi, index: p.i, calibration: d.calibration, values: { x_mm: d.x_mm, y_mm: d.y_mm, z_mm: d.z_mm, rotation_deg: d.rotation_deg } });
  };
  return (
    <div className="scatter-panels" data-testid={props.testid}>
      {PAIRS.map(([a, b], k) => {
        const toSvg = (p: Pt): [number, number] => {
          const d = props.groups[p.gi].deviation_scatter[p.i];
          return [c + d[a] * sc, c - d[b] * sc];
        };
        return (
          <svg key={k} viewBox={`0 0 ${S + m / 2} ${S + m / 2}`} role="img" aria-label={`Deviation ${a[0]}-${b[0]} [mm]`} data-testid={`${props.testid}-${a[0]}${b[0]}`}
            onClick={(e) => { const p = pickNearest(e, pts, toSvg, S + m / 2); if (p) pick(p); }}>
            <rect x={c - lim * sc} y={c - lim * sc} width={2 * lim * sc} height={2 * lim * sc} fill="#fafbfc" stroke="#d5dbe2" />
            {[-0.5, 0.5].map((f) => (
              <g key={f} stroke="#e6e9ed"><line x1={c + f * lim * sc} x2={c + f * lim * sc} y1={c - lim * sc} y2={c + lim * sc} /><line y1={c + f * lim * sc} y2={c + f * lim * sc} x1={c - lim * sc} x2={c + lim * sc} /></g>
            ))}
            <line x1={c - lim * sc} x2={c + lim * sc} y1={c} y2={c} stroke="#9aa5b1" />
            <line y1={c - lim * sc} y2={c + lim * sc} x1={c} x2={c} stroke="#9aa5b1" />
            <text x={c + lim * sc} y={c + lim * sc + 16} fontSize={11} textAnchor="end" fill="#5b6775">{a[0]} [mm] (±{lim})</text>
            <text x={c - lim * sc} y={c - lim * sc - 6} fontSize={11} fill="#5b6775">{b[0]} [mm]</text>
            {props.groups.map((g, gi) => g.deviation_scatter.map((d, i) => {
              const [x, y] = toSvg({ x: 0, y: 0, gi, i });
              const sel = props.selected?.kind === 'deviation' && props.selected.groupIndex === gi && props.selected.index === i;
              return <Mark key={`${gi}-${i}`} gi={gi} i={i} x={x} y={y} selected={sel} testid={`${props.testid}-${a[0]}${b[0]}-pt-${gi}-${i}`}
                label={`${d.calibration} (${g.name}): ${a[0]} ${fmt(d[a], 2)} mm, ${b[0]} ${fmt(d[b], 2)} mm`} />;
            }))}
          </svg>
        );
      })}
    </div>
  );
}

function medianDepthCircle(circles: Circle[]): Circle | null {
  if (!circles.length) return null;
  const s = [...circles].sort((p, q) => (p.depth_mm ?? 0) - (q.depth_mm ?? 0));
  return s[Math.floor(s.length / 2)];
}

export function StudyOffsetScatter(props: { groups: StudyGroupDoc[]; selected: PickedPoint | null; onPick: (p: PickedPoint) => void; testid: string }) {
  const S = 400;
  const m = 40;
  const sel = props.selected?.kind === 'offset' ? props.selected : null;
  // The circles: of the tapped point's shot, else of the shot at the median depth (as the report).
  const circleSets: { key: string; circle: Circle }[] = [];
  const seen = new Set<string>();
  props.groups.forEach((g, gi) => {
    if (sel && sel.groupIndex !== gi) return;
    const c = sel ? g.circles.find((x) => x.shot === sel.shot) ?? null : medianDepthCircle(g.circles);
    const k = String(g.evaluation_set ?? gi);
    if (c && !seen.has(k)) { seen.add(k); circleSets.push({ key: k, circle: c }); }
  });
  const all = props.groups.flatMap((g) => g.offset_scatter.flatMap((p) => [Math.abs(p.dx_px), Math.abs(p.dy_px)]));
  const circ = circleSets.flatMap((c) => Object.values(c.circle.offsets_px).flatMap((cv) => cv.flatMap(([x, y]) => [Math.abs(x), Math.abs(y)])));
  const lim = niceLimit(Math.max(1, ...all, ...circ) * 1.08);
  const sc = (S / 2 - m / 2 - 8) / lim;
  const c = S / 2 + m / 4;
  const pts: Pt[] = props.groups.flatMap((g, gi) => g.offset_scatter.map((_, i) => ({ x: 0, y: 0, gi, i })));
  const toSvg = (p: Pt): [number, number] => {
    const d = props.groups[p.gi].offset_scatter[p.i];
    return [c + d.dx_px * sc, c + d.dy_px * sc]; // image rows point down
  };
  const W = S + m / 2;
  return (
    <div className="offset-grid">
      <svg viewBox={`0 0 ${W} ${W}`} role="img" aria-label="Offset scatter: reprojected ground truth minus measured image point [px]" data-testid={props.testid}
        onClick={(e) => {
          const p = pickNearest(e, pts, toSvg, W);
          if (!p) return;
          const g = props.groups[p.gi];
          const d = g.offset_scatter[p.i];
          props.onPick({ kind: 'offset', group: g.name, groupIndex: p.gi, index: p.i, calibration: d.calibration, shot: d.shot, values: { dx_px: d.dx_px, dy_px: d.dy_px, e_perp_mm: d.e_perp_mm, e_px: d.e_px } });
        }}>
        <rect x={c - lim * sc} y={c - lim * sc} width={2 * lim * sc} height={2 * lim * sc} fill="#fafbfc" stroke="#d5dbe2" />
        {[-0.5, 0.5].map((f) => (
          <g key={f} stroke="#e6e9ed"><line x1={c + f * lim * sc} x2={c + f * lim * sc} y1={c - lim * sc} y2={c + lim * sc} /><line y1={c + f * lim * sc} y2={c + f * lim * sc} x1={c - lim * sc} x2={c + lim * sc} /></g>
        ))}
        <line x1={c - lim * sc} x2={c + lim * sc} y1={c} y2={c} stroke="#9aa5b1" />
        <line y1={c - lim * sc} y2={c + lim * sc} x1={c} x2={c} stroke="#9aa5b1" />
        <text x={c + lim * sc} y={c + lim * sc + 16} fontSize={11} textAnchor="end" fill="#5b6775">dx [px] (±{lim})</text>
        <text x={c - lim * sc} y={c - lim * sc - 6} fontSize={11} fill="#5b6775">dy [px] (down)</text>
        {circleSets.map(({ key, circle }) => Object.entries(circle.offsets_px).map(([r, curve]) => {
          if (!curve.length) return null;
          const d = curve.map(([x, y], i) => `${i ? 'L' : 'M'}${(c + x * sc).toFixed(1)},${(c + y * sc).toFixed(1)}`).join('') + 'Z';
          const right = curve.reduce((b, p) => (p[0] > b[0] ? p : b), curve[0]);
          return (
            <g key={`${key}-${r}`} data-testid={`${props.testid}-circle-${r}`}>
              <path d={d} fill="none" stroke="#6b7785" strokeDasharray="5 4" strokeWidth={1.2} />
              <text x={c + right[0] * sc + 4} y={c + right[1] * sc} fontSize={11} fill="#47525e">{Number(r) / 10} cm</text>
            </g>
          );
        }))}
        {props.groups.map((g, gi) => g.offset_scatter.map((d, i) => {
          const [x, y] = toSvg({ x: 0, y: 0, gi, i });
          const s = sel?.groupIndex === gi && sel.index === i;
          return <Mark key={`${gi}-${i}`} gi={gi} i={i} x={x} y={y} selected={s} testid={`${props.testid}-pt-${gi}-${i}`}
            label={`${d.calibration}, shot ${d.shot + 1}: dx ${fmt(d.dx_px, 2)} px, dy ${fmt(d.dy_px, 2)} px`} />;
        }))}
      </svg>
    </div>
  );
}

export function GroupLegend(props: { groups: { name: string; n?: number }[]; testid?: string }) {
  return (
    <div className="legend" data-testid={props.testid}>
      {props.groups.map((g, gi) => (
        <span key={g.name}>
          <svg width="16" height="16" viewBox="0 0 16 16" aria-hidden="true" style={{ verticalAlign: '-0.2rem', marginRight: 4 }}>
            <path d={markerPath(MARKERS[gi % MARKERS.length], 8, 8, 5)} fill={GROUP_COLOURS[gi % GROUP_COLOURS.length]} fillOpacity={0.25} stroke={GROUP_COLOURS[gi % GROUP_COLOURS.length]} strokeWidth={1.6} />
          </svg>
          {g.name}{g.n !== undefined ? ` (N = ${g.n})` : ''}
        </span>
      ))}
    </div>
  );
}

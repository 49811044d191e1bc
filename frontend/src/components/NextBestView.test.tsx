import { cleanup, render, screen } from '@testing-library/react';
import { afterEach, describe, expect, it } from 'vitest';
import { TopView, effectText, gainText, type Candidate, type NextBest } from './NextBestView';

afterEach(cleanup);

const sigma = (t: number, r: number) => ({ translation_mm: t, rotation_deg: r, reached: false, per_axis: {}, plate_scale: {} });
const pick = {
  kind: 'capture', rank: 1, predicted_sigma: sigma(0.7223, 0.0309), gain: 0.8, score: 0.9, instruction: 'Drive.',
  position_tcs: [1000, -2000, 900], look_at_tcs: [1000, 0, 900],
} as unknown as Candidate;
const nb = {
  session_id: 1, result_id: 1, target: { translation_mm: 1, rotation_deg: 0.05, source: 'default' }, current: sigma(1.929, 0.0695),
  candidates: [pick], n_offered: 1, lowest: pick, pending: { chain_images: 0, captures: 0 },
  top_view: {
    plates: [{ name: 'P0', centre_tcs: [0, 0, 900] }, { name: 'P2', centre_tcs: [2000, 0, 900] }],
    chain_images: [{ position_tcs: [500, -700, 1200] }], captures: [{ position_tcs: [1100, -1900, 900] }],
  },
} as unknown as NextBest;

describe('NextBestView', () => {
  it('says the predicted gain as σ now → after', () => {
    expect(gainText(nb.current, pick.predicted_sigma)).toBe('σ_t 1.93 → 0.72 mm, σ_r 0.070 → 0.031°');
  });
  it('says what an evaluation shot buys instead of a gain it does not have', () => {
    const shot = { ...pick, kind: 'shot', predicted_sigma: nb.current, gain: 0, buys: 'Tests the delivered sigma at 4.5 m.' } as unknown as Candidate;
    expect(effectText(nb, shot)).toBe('Tests the delivered sigma at 4.5 m.');
    expect(effectText(nb, pick)).toBe('σ_t 1.93 → 0.72 mm, σ_r 0.070 → 0.031°');
  });
  it('draws the plates and the suggested position inside the top view, seen from above', () => {
    render(<TopView nb={nb} pick={pick} testid="tv" />);
    const svg = screen.getByTestId('tv');
    const size = Number(svg.getAttribute('width'));
    const ring = screen.getByTestId('tv-pick');
    const x = Number(ring.getAttribute('cx'));
    const y = Number(ring.getAttribute('cy'));
    expect(x).toBeGreaterThan(0);
    expect(x).toBeLessThan(size);
    expect(y).toBeGreaterThan(0);
    expect(y).toBeLessThan(size);
    expect(svg.textContent).toContain('P0');
    const rects = svg.querySelectorAll('rect');
    // TCS y up is screen y down: the suggestion (y = -2000) is drawn below the plates (y = 0)
    expect(y).toBeGreaterThan(Number(rects[0].getAttribute('y')));
  });
});

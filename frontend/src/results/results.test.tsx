import { cleanup, fireEvent, render, screen } from '@testing-library/react';
import { afterEach, describe, expect, it } from 'vitest';
import { matFromEulerZYXDeg } from '../lib/pose';
import { candidateDesign } from '../screens/PlannerPage';
import { AdjustmentBlock, BudgetChart, rotationDiffDeg } from './Adjustment';
import type { Adjusted, Budget, StudyGroupDoc } from './api';
import { budgetColour, niceLimit } from './format';
import { StudyOffsetScatter, type PickedPoint } from './StudyCharts';

afterEach(cleanup);

const budget: Budget = {
  groups: [
    { group: 'chain link P0-P1', kind: 'random', H_ccs_rcs: { sigma: [1, 1, 1, 1, 1, 1], variance_fraction: [0.5, 0.2, 0.1, 0.25, 0.6, 0] } },
    { group: 'robot captures', kind: 'random', H_ccs_rcs: { sigma: [1, 1, 1, 1, 1, 1], variance_fraction: [0.5, 0.8, 0.9, 0.75, 0.4, 1] } },
  ],
};

describe('adjustment block', () => {
  it('shows sigma per axis, the difference to the sequential pose and outliers by name', () => {
    const Hs = matFromEulerZYXDeg(-90, 0, 180, [10, 20, 30]);
    const Ha = matFromEulerZYXDeg(-90, 0.5, 180, [11, 20, 30]);
    const adj: Adjusted = {
      H_ccs_rcs: Ha,
      sigmas: { H_ccs_rcs: { translation_mm: [0.5, 1.25, -0], rotation_deg: [0.01, 0.02, 0.03] }, H_rcs_ccs: { translation_mm: [1, 2, 3], rotation_deg: [0, 0, 0] } },
      sequential: { H_ccs_rcs: Hs, difference_translation_mm: 1, difference_rotation_deg: 0.5 },
      budget,
      outliers: [{ kind: 'nest', message: 'nest 2: 2.1 mm off; normal component only' }],
    };
    render(<AdjustmentBlock adjusted={adj} sequentialH={Hs} testid="a" />);
    expect(screen.getByTestId('a-sigma-tx').textContent).toBe('0.500');
    expect(screen.getByTestId('a-sigma-ty').textContent).toBe('1.250');
    expect(screen.getByTestId('a-sigma-rz').textContent).toBe('0.0300');
    expect(screen.getByTestId('a-diff-t').textContent).toBe('1.000');
    expect(screen.getByTestId('a-outlier-0').textContent).toMatch(/nest 2: 2.1 mm off/);
    expect(rotationDiffDeg(Ha, Hs)).toBeCloseTo(0.5, 6);
  });
  it('says what the sigma includes, the defaults used, U (k = 2) and what cuts the dominant term', () => {
    const H = matFromEulerZYXDeg(-90, 0, 180, [10, 20, 30]);
    const text = 'the largest term is systematic: plate print scale (70 % of the translation variance, 10 % of the rotation\'s): measure the plates; without it sigma_t 3.10 -> 1.20 mm, sigma_r 0.050 -> 0.048 deg';
    const adj: Adjusted = {
      H_ccs_rcs: H,
      sigmas: { H_ccs_rcs: { translation_mm: [0.5, 1.25, 2], rotation_deg: [0.01, 0.02, 0.03] }, H_rcs_ccs: { translation_mm: [1, 2, 3], rotation_deg: [0, 0, 0] } },
      covariance: { includes_systematic: true, terms: ['robot captures', 'systematic: plate print scale', 'systematic: floor tilt (common to the poses)'] },
      uncertainty_inputs: { defaults_used: ['robot.floor_tilt_sigma_deg'] },
      budget: { ...budget, advice: { text } },
    };
    render(<AdjustmentBlock adjusted={adj} sequentialH={H} testid="a" />);
    expect(screen.getByTestId('a-u2-tz').textContent).toBe('4.000');
    expect(screen.getByTestId('a-covers-terms').textContent).toMatch(/systematic terms: plate print scale, floor tilt \(common to the poses\)/);
    expect(screen.getByTestId('a-covers-defaults').textContent).toMatch(/robot\.floor_tilt_sigma_deg/);
    expect(screen.getByTestId('a-covers-advice').textContent).toContain('sigma_t 3.10 -> 1.20 mm');
    cleanup();
    render(<AdjustmentBlock adjusted={{ ...adj, covariance: { includes_systematic: false, terms: ['robot captures'] } }} sequentialH={H} testid="b" />);
    expect(screen.getByTestId('b-covers-random-only').textContent).toMatch(/random measurement noise only/);
  });
  it('lists each plate\'s print scale, held or estimated, with the print-scale warning beside its plate', () => {
    const H = matFromEulerZYXDeg(-90, 0, 180, [10, 20, 30]);
    const est = 1.0035;
    const sig = 0.00043;
    const msg = 'plate P2 is printed 0.35 % large (+0.35 % +- 0.04 %, 8.1 sigma); the calibration estimated it, but measure plate P2 across its 12 squares (nominal 312.00 mm, expected 313.08 mm) and enter the factor as plate_scale.P2';
    const adj: Adjusted = {
      H_ccs_rcs: H,
      sequential: { H_ccs_rcs: H },
      plate_scale: {
        P0: { estimate: 0.9963, sigma: 0.0003, observable: false, prior: 0.9963, prior_sigma: 0.0003, source: 'measured', sigma_if_estimated: 0.00021, field: 'plate_scale.P0' },
        P1: { estimate: 1, sigma: null, observable: false, held: 'not observable', prior: 1, prior_sigma: 0.003, source: 'nominal', sigma_if_estimated: 0.0017, field: 'plate_scale.P1' },
        P2: { estimate: est, sigma: sig, observable: true, prior: 1, prior_sigma: 0.003, source: 'nominal', sigma_if_estimated: sig, field: 'plate_scale.P2' },
      },
    };
    const checks = [
      { id: 'robot.lever_arm', status: 'warn' as const, message: 'not this one', field: 'plate_scale.P1' },
      { id: 'plates.print_scale', status: 'warn' as const, message: msg, field: 'plate_scale.P2', value: 0.35, limit: 0.05, unit: '%' },
    ];
    render(<AdjustmentBlock adjusted={adj} sequentialH={H} checks={checks} testid="a" />);
    const table = screen.getByRole('table', { name: 'Print scale of the plates' });
    expect(table.getAttribute('data-testid')).toBe('a-plate-scale');
    expect(table.querySelectorAll('tbody tr').length).toBe(3);
    const cell = (p: string, c: string) => screen.getByTestId(`a-plate-scale-${p}-${c}`).textContent;
    // expected strings from the numbers, not from the component's helpers
    expect(cell('P2', 'pct')).toBe(`+${(100 * (est - 1)).toFixed(3)} %`);
    expect(cell('P2', 'pct')).toBe('+0.350 %');
    expect(cell('P2', 'sigma')).toBe(`± ${(100 * sig).toFixed(3)} %`);
    expect(cell('P2', 'z')).toBe(((est - 1) / sig).toFixed(1));
    expect(cell('P2', 'z')).toBe('8.1');
    expect(cell('P2', 'status')).toBe('estimated');
    expect(screen.getByTestId('a-plate-scale-P2-badge').className).toMatch(/warn/);
    expect(screen.getByTestId('a-plate-scale-P2-message').textContent).toBe(msg);
    // held: the measured one at its factor with its sigma, the nominal one without; no z, no badge
    expect(cell('P0', 'pct')).toBe('\u22120.370 %');
    expect(cell('P0', 'sigma')).toBe('± 0.030 %');
    expect(cell('P0', 'z')).toBe('—');
    expect(cell('P0', 'status')).toMatch(/^held at measured size/);
    expect(cell('P1', 'pct')).toBe('0.000 %');
    expect(cell('P1', 'sigma')).toBe('—');
    expect(cell('P1', 'status')).toMatch(/^held at nominal size/);
    expect(screen.getByTestId('a-plate-scale-P1-held').textContent).toBe(' (not observable with these images and captures)');
    expect(screen.queryByTestId('a-plate-scale-P0-held')).toBeNull(); // no reason given: none shown
    expect(screen.getByTestId('a-plate-scale-P1-would-be').textContent).toBe(`σ if estimated: ${(100 * 0.0017).toFixed(3)} %`);
    expect(cell('P1', 'check')).toBe('—');
    expect(screen.queryByTestId('a-plate-scale-P1-badge')).toBeNull();
    expect(screen.queryByTestId('a-plate-scale-P0-badge')).toBeNull();
  });
  it('renders no print-scale table for results without plate_scale', () => {
    const H = matFromEulerZYXDeg(0, 0, 0);
    render(<AdjustmentBlock adjusted={{ H_ccs_rcs: H, sequential: { H_ccs_rcs: H } }} sequentialH={H} testid="a" />);
    expect(screen.getByTestId('a')).toBeTruthy();
    expect(screen.queryByTestId('a-plate-scale')).toBeNull();
    expect(screen.queryByText('Print scale of the plates')).toBeNull();
  });
  it('shows the error of a failed adjustment', () => {
    render(<AdjustmentBlock adjusted={{ error: 'singular normal matrix' }} sequentialH={matFromEulerZYXDeg(0, 0, 0)} testid="a" />);
    expect(screen.getByTestId('a-error').textContent).toMatch(/singular normal matrix/);
  });
  it('stacks each axis to 100 % with a colour per group name', () => {
    render(<BudgetChart budget={budget} testid="b" />);
    for (const ax of ['rx', 'ty', 'tz']) {
      const f = [0, 1].map((k) => Number(screen.getByTestId(`b-seg-${ax}-${k}`).getAttribute('data-fraction')));
      expect(f[0] + f[1]).toBeCloseTo(1, 4);
    }
    expect(budgetColour('robot captures', 0, ['robot captures'])).toBe(budgetColour('robot captures', 3, ['chain link P0-P1', 'robot captures']));
    expect(niceLimit(13)).toBe(20);
    expect(niceLimit(0.7)).toBe(1);
  });
});

describe('study offset scatter', () => {
  it('names the calibration and shot of a tapped point', () => {
    const groups: StudyGroupDoc[] = [{
      name: 'Scene A', deviation_scatter: [], circles: [{ shot: 1, depth_mm: 3000, offsets_px: { 10: [[3, 0], [0, 3], [-3, 0], [0, -3]] } }],
      offset_scatter: [{ calibration: 'cal 1', shot: 0, dx_px: 1, dy_px: 2 }, { calibration: 'cal 2', shot: 1, dx_px: -2, dy_px: 0.5 }],
    }];
    let got: PickedPoint | null = null;
    render(<StudyOffsetScatter groups={groups} selected={null} onPick={(p) => { got = p; }} testid="o" />);
    fireEvent.click(screen.getByTestId('o-pt-0-1').querySelector('path')!);
    expect(got).toMatchObject({ calibration: 'cal 2', shot: 1, group: 'Scene A' });
    expect(screen.getByTestId('o-circle-10')).toBeTruthy();
  });
});

describe('planner candidates', () => {
  it('builds the API design and refuses bad numbers naming the field', () => {
    const c = { name: 'B', template: 'B' as const, intermediate: '2', span: '900', images: '2', captures: '3', mc: '0' };
    expect(candidateDesign(c, 1).design).toEqual({ name: 'B', scene: 'B', images_per_link: 2, captures: 3, monte_carlo: 0 });
    expect(candidateDesign({ ...c, template: 'custom', intermediate: '3' }, 1).design).toMatchObject({ n_intermediate: 3, span_mm: 900 });
    expect(candidateDesign({ ...c, mc: '51' }, 1).problem).toMatch(/Monte Carlo/);
    expect(candidateDesign({ ...c, captures: '1.5' }, 1).problem).toMatch(/robot captures/);
  });
});

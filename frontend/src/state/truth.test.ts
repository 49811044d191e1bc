import { describe, expect, it } from 'vitest';
import type { components } from '../api/schema';
import detailJson from './__fixtures__/session-detail.json';
import { fromServer, sessionReducer } from './hydrate';
import { checksOfField, checksOfStep, nestsSync, resultChecks, stepOfField, trueStepStatus } from './truth';
import { initialState, wizardReducer, type Vec3Text } from './wizard';

type S = components['schemas'];
const detail = detailJson as unknown as S['SessionDetail'];

const failing = {
  H_ccs_rcs: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
  checks: [
    { id: 'lever_arm', status: 'fail', message: 'the reflector looks like metres', field: 'robot.reflector_rcs', value: 2.8, limit: 2500, unit: 'mm' },
    { id: 'capture_consistency', status: 'fail', message: 'capture 2 disagrees', field: 'captures[1].robot_pose.yaw_deg', value: 5, limit: 0.5, unit: 'deg' },
    { id: 'eval_in_image', status: 'pass', message: 'ok', field: 'evaluation.reference_point_tcs' },
    { id: 'bad', status: 'maybe', message: 'dropped' },
  ],
};

describe('checks of a result', () => {
  it('reads checks tolerantly (older results have none) and maps fields to steps', () => {
    expect(resultChecks({})).toEqual([]);
    expect(resultChecks(null)).toEqual([]);
    expect(resultChecks(failing).map((c) => c.id)).toEqual(['lever_arm', 'capture_consistency', 'eval_in_image']);
    expect(stepOfField('captures[1].robot_pose.yaw_deg')).toBe(3);
    expect(stepOfField('evaluation.reference_point_tcs')).toBe(4);
    expect(stepOfField('tracker.nests.g')).toBe(2);
    expect(stepOfField('chain[0]')).toBe(1);
    expect(stepOfField('robot.reflector_rcs')).toBe(0);
    expect(checksOfStep(failing, 3).map((c) => c.id)).toEqual(['capture_consistency']);
    expect(checksOfStep(failing, 5)).toHaveLength(3);
    expect(checksOfField(failing, 'captures[1]').map((c) => c.id)).toEqual(['capture_consistency']);
    expect(checksOfField(failing, 'captures[0]')).toEqual([]);
  });
});

describe('nests: not entered / edited here / stored', () => {
  const server = { ...fromServer(detail), step: 2 as const };
  it('is stored when the screen shows what the service holds', () => {
    expect(nestsSync(server, detail)).toEqual({ state: 'stored', differs: [] });
  });
  it('is "edited, not stored" after the unit changes from mm to m, with the same digits', () => {
    const s = wizardReducer(server, { type: 'setTrackerUnit', unit: 'm' });
    const sync = nestsSync(s, detail);
    expect(sync.state).toBe('edited');
    expect(sync.differs).toEqual(['tracker reading of nest r', 'tracker reading of nest g', 'tracker reading of nest b']);
    // ...and stored again when the values, converted, are the stored ones.
    const r = detail.object.tracker_nests.find((x) => x.point_name === 'r')!;
    const back = wizardReducer(s, { type: 'setTracker', nest: 'r', value: r.value_mm.map((v) => String(v / 1000)) as Vec3Text });
    expect(nestsSync(back, detail).differs).not.toContain('tracker reading of nest r');
  });
  it('is empty on a new session', () => {
    const fresh = { ...initialState(), sessionId: '9' };
    const empty = { ...detail, object: { ...detail.object, tracker_nests: [], nests_in_reference_plate: null } } as S['SessionDetail'];
    expect(nestsSync(fresh, empty).state).toBe('empty');
  });
});

describe('step badges from the server and the checks', () => {
  const server = sessionReducer({ ...initialState(), sessionId: String(detail.id) },
    { type: 'server', server: fromServer(detail), fallbackDraft: null, readOnly: false, result: { H_ccs_rcs: failing.H_ccs_rcs } });
  it('marks a complete step done, and not done once a check of its inputs fails', () => {
    expect(trueStepStatus(server, 3, detail).done).toBe(true);
    const withChecks = { ...server, result: failing };
    const st = trueStepStatus(withChecks, 3, detail);
    expect(st.done).toBe(false);
    expect(st.failing.map((c) => c.id)).toEqual(['capture_consistency']);
    expect(st.missing).toContain('check capture_consistency fails: capture 2 disagrees');
    expect(trueStepStatus(withChecks, 5, detail).failing).toHaveLength(2);
  });
  it('a brand-new session: evaluation is not ✓ and the capture step asks for a capture before the run', () => {
    const empty = {
      ...detail, captures: [], evaluation: null, latest_result_id: null,
      completeness: { complete: false, missing: [{ field: 'captures', message: 'no robot capture yet (POST /api/sessions/{id}/captures)' }] },
    } as unknown as S['SessionDetail'];
    const fresh = { ...initialState(), sessionId: '9' };
    expect(trueStepStatus(fresh, 4, empty).done).toBe(false);
    expect(trueStepStatus(fresh, 4, empty).skipped).toBe(true);
    expect(trueStepStatus(fresh, 4, empty).missing).toEqual([]);
    const cap = trueStepStatus(fresh, 3, empty);
    expect(cap.missing).not.toContain('run the calibration');
    expect(cap.missing[0]).toBe('at least one robot capture');
  });
});

import { describe, expect, it } from 'vitest';
import type { components } from '../api/schema';
import detailJson from './__fixtures__/session-detail.json';
import detectionsJson from './__fixtures__/image-detections.json';
import { stepStatus } from './convert';
import { chainOrder, fromServer, judgeDetections, mergeDraft, sessionReducer } from './hydrate';
import { wizardReducer } from './wizard';

type S = components['schemas'];
// A real GET /api/sessions/{id} answer of the demo (Scene A), corner lists shortened.
const detail = detailJson as unknown as S['SessionDetail'];
const detections = detectionsJson as unknown as S['ImageDetections'];

describe('chainOrder', () => {
  it('follows the links from the reference plate, in either direction', () => {
    expect(chainOrder('P0', ['P2', 'P1', 'P0'], [{ plates: ['P1', 'P2'] }, { plates: ['P0', 'P1'] }])).toEqual(['P0', 'P1', 'P2']);
    expect(chainOrder('P0', ['P0', 'P1', 'P2'], [{ plates: ['P1', 'P0'] }])).toEqual(['P0', 'P1', 'P2']);
    expect(chainOrder('P0', ['P0'], [])).toEqual(['P0']);
  });
});

describe('judgeDetections', () => {
  it('finds both plates of a link in the service\'s detections', () => {
    const j = judgeDetections(detections, ['P0', 'P1']);
    expect(j.found.map((f) => f.plate)).toEqual(['P0', 'P1', 'P2']);
    expect(j.found[0].points?.length).toBeGreaterThan(0);
    expect(j.flags.filter((f) => f.code === 'missing' || f.code === 'swapped')).toEqual([]);
  });
  it('flags a missing plate, a swapped image and a weak plate with advice', () => {
    const missing = judgeDetections(detections, ['P0', 'P3']);
    expect(missing.flags[0].code).toBe('missing');
    expect(missing.flags[0].message).toMatch(/P3 was not found.*move the camera closer/);
    const onlyP2 = { ...detections, detections: detections.detections.filter((d) => d.plate === 'P2') };
    const swapped = judgeDetections(onlyP2, ['P0', 'P1']);
    expect(swapped.flags[0].code).toBe('swapped');
    expect(swapped.flags[0].message).toMatch(/shows P2 instead of P0 and P1/);
    const weak = { ...detections, detections: detections.detections.map((d) => (d.plate === 'P0' ? { ...d, n_corners: 6 } : d)) };
    expect(judgeDetections(weak, ['P0', 'P1']).flags.map((f) => f.code)).toEqual(['weak']);
    const blurred = { ...detections, detections: detections.detections.map((d) => (d.plate === 'P1' ? { ...d, rms_px: 1.2 } : d)) };
    expect(judgeDetections(blurred, ['P0', 'P1']).flags[0].message).toMatch(/RMS 1.20 px/);
    const noPose = { ...detections, detections: detections.detections.map((d) => (d.plate === 'P1' ? { ...d, pose_ok: false, pose_error: 'IPPE ambiguity' } : d)) };
    expect(judgeDetections(noPose, ['P0', 'P1']).flags[0].message).toMatch(/P1 was not found \(IPPE ambiguity\)/);
    expect(judgeDetections(null, ['P0', 'P1']).flags[0].code).toBe('pending');
  });
});

describe('fromServer', () => {
  const s = fromServer(detail);
  it('shows every image of a link, grouped by link in the stored order', () => {
    const [a, b] = detail.object.chain;
    const chain = [a, { ...b, id: 901, index: 1 }, { ...a, id: 902, index: 2, filename: 'chain/03.png' }, { ...b, id: 903, index: 3, filename: 'chain/04.png' }];
    const many = fromServer({ ...detail, object: { ...detail.object, chain } });
    expect(many.chain.links.map((l) => l.images.map((i) => i.image.itemId))).toEqual([[String(a.id), '902'], ['901', '903']]);
    expect(many.chain.links[0].images[1].image.itemIndex).toBe(2);
    expect(many.chain.links[1].images[1].image.fileName).toBe('04.png');
  });
  it('builds the wizard state of a computed session', () => {
    expect(s.sessionId).toBe(String(detail.id));
    expect(s.setup.chainOrder).toEqual(['P0', 'P1', 'P2']);
    expect(s.setup.cameras.map((c) => c.key).sort()).toEqual(['aux', 'robot']);
    expect(s.chain.links).toHaveLength(2);
    expect(s.chain.links[0].images.map((i) => i.image.imageId)).toEqual([String(detail.object.chain[0].image_id)]);
    expect(s.chain.links[0].images[0].image.itemId).toBe(String(detail.object.chain[0].id));
    expect(s.nests.names).toEqual(['r', 'g', 'b']);
    expect(s.nests.trackerUnit).toBe('mm');
    expect(Number(s.nests.tracker.r[0])).toBe(detail.object.tracker_nests.find((r) => r.point_name === 'r')!.value[0]);
    expect(s.captures).toHaveLength(detail.captures.length);
    expect(s.evaluation.shots).toHaveLength(detail.evaluation!.shots.length);
    expect(s.evaluation.unit).toBe('mm');
    expect(s.job?.state).toBe('succeeded');
    expect(s.setup.robotName).toBe(`robot ${detail.robot.id}`);
  });
  it('is complete for every step but the result (fetched separately)', () => {
    for (const step of [0, 1, 2, 4] as const) expect(stepStatus(s, step).missing).toEqual([]);
    expect(stepStatus(s, 3).missing).toEqual(['run the calibration']);
    expect(stepStatus({ ...s, result: { H_ccs_rcs: [] } }, 3).done).toBe(true);
  });
});

describe('mergeDraft', () => {
  const server = fromServer(detail);
  it('keeps what was typed on the tablet and what was not sent yet', () => {
    let draft = wizardReducer(server, { type: 'setReference', value: ['1', '2', '3'], unit: 'm' });
    draft = wizardReducer(draft, { type: 'addShot' });
    draft = wizardReducer(draft, { type: 'addCapture', plate: 'P2', camera: 'robot' });
    const m = mergeDraft(server, draft);
    expect(m.evaluation.reference).toEqual(['1', '2', '3']);
    expect(m.evaluation.unit).toBe('m');
    expect(m.evaluation.shots).toHaveLength(server.evaluation.shots.length + 1);
    expect(m.captures).toHaveLength(server.captures.length + 1);
  });
  it('does not duplicate items the service already has', () => {
    let draft = wizardReducer(server, { type: 'addShot' });
    const id = draft.evaluation.shots[draft.evaluation.shots.length - 1].id;
    draft = wizardReducer(draft, { type: 'setShot', id, patch: { itemId: '99' } });
    expect(mergeDraft(server, draft).evaluation.shots).toHaveLength(server.evaluation.shots.length);
  });
  it('ignores a draft of another session', () => {
    expect(mergeDraft(server, { ...server, sessionId: 'other', name: 'x' }).name).toBe(server.name);
  });
});

describe('sessionReducer', () => {
  it('merges the server\'s view into the state current when it arrives', () => {
    const server = fromServer(detail);
    let s = sessionReducer(server, { type: 'addShot' });
    const id = s.evaluation.shots[s.evaluation.shots.length - 1].id;
    // An upload finished while GET /api/sessions/{id} was in flight:
    s = sessionReducer(s, { type: 'setShot', id, patch: { image: { imageId: '42', fileName: 'eval.png' } } });
    s = sessionReducer(s, { type: 'server', server, fallbackDraft: null, readOnly: false, result: { H_ccs_rcs: [] } });
    expect(s.evaluation.shots.find((x) => x.id === id)?.image?.imageId).toBe('42');
    expect(s.result).toEqual({ H_ccs_rcs: [] });
  });
});

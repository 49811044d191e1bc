import { beforeEach, describe, expect, it } from 'vitest';
import { cameraSpec, plateSpec, robotPose, setupProblems, stepStatus, trackerMm } from './convert';
import { adoptNewDraft, loadDraft, saveDraft } from './draft';
import { initialState, unusable, wizardReducer, type Action, type WizardState } from './wizard';

function run(actions: Action[], s: WizardState = initialState()): WizardState {
  return actions.reduce(wizardReducer, s);
}

const aux = { width: '5136', height: '3856', fx: '3428.57', fy: '3428.57', cx: '2567.5', cy: '1927.5', dist: '-0.1, 0.05, 0, 0, 0' };

function setUp(): WizardState {
  return run([
    { type: 'setRobot', name: 'AMR-7', reflector: ['10', '-20', '350'], unit: 'mm' },
    { type: 'setCamera', key: 'aux', patch: aux },
    { type: 'setCamera', key: 'robot', patch: { ...aux, width: '5328', height: '4608' } },
    { type: 'setSession', sessionId: 's1' },
  ]);
}

describe('wizard reducer', () => {
  it('starts at set-up with P0 and P1 and one link', () => {
    const s = initialState();
    expect(s.step).toBe(0);
    expect(s.setup.chainOrder).toEqual(['P0', 'P1']);
    expect(s.chain.links.map((l) => l.plates)).toEqual([['P0', 'P1']]);
  });

  it('is pure: the previous state is untouched', () => {
    const s0 = initialState();
    const snapshot = JSON.stringify(s0);
    const s1 = wizardReducer(s0, { type: 'setTracker', nest: 'r', value: ['1', '2', '3'] });
    expect(JSON.stringify(s0)).toBe(snapshot);
    expect(s1.nests.tracker.r).toEqual(['1', '2', '3']);
    expect(s1.nests.tracker.g).toBe(s0.nests.tracker.g);
  });

  it('adds and removes plates, keeping links and captures consistent', () => {
    let s = run([
      { type: 'addPlate', plate: { name: 'P2', squaresX: '16', squaresY: '11', squareMm: '20', markerMm: '15', dictionary: 'DICT_5X5_1000', firstId: '70', legacy: false } },
      { type: 'addCapture', plate: 'P2', camera: 'robot' },
    ]);
    expect(s.setup.chainOrder).toEqual(['P0', 'P1', 'P2']);
    expect(s.chain.links.map((l) => l.plates)).toEqual([['P0', 'P1'], ['P1', 'P2']]);
    s = wizardReducer(s, { type: 'removePlate', name: 'P2' });
    expect(s.chain.links.map((l) => l.plates)).toEqual([['P0', 'P1']]);
    expect(s.captures[0].plate).toBe('P1');
    // renaming carries through
    s = wizardReducer(s, { type: 'setPlate', name: 'P1', patch: { name: 'OBS' } });
    expect(s.chain.links[0].plates).toEqual(['P0', 'OBS']);
    expect(s.captures[0].plate).toBe('OBS');
    // a rename onto an existing name is refused
    expect(wizardReducer(s, { type: 'setPlate', name: 'OBS', patch: { name: 'P0' } })).toBe(s);
  });

  it('keeps uploaded link results when the chain grows', () => {
    let s = wizardReducer(initialState(), { type: 'linkResult', index: 0, image: { imageId: 'i1', fileName: 'a.png' }, found: [{ plate: 'P0', corners: 54, rms_px: 0.1 }], flags: [] });
    s = wizardReducer(s, { type: 'addPlate', plate: { ...s.setup.plates[1], name: 'P2', firstId: '70' } });
    expect(s.chain.links[0].images.map((i) => i.image.imageId)).toEqual(['i1']);
    expect(s.chain.links[1].images).toEqual([]);
    expect(wizardReducer(s, { type: 'linkError', index: 5, error: 'x' })).toBe(s);
    s = wizardReducer(s, { type: 'linkError', index: 1, error: 'not an image' });
    expect(s.chain.links[1].error).toBe('not an image');
  });

  it('holds every image of a link: adds, replaces in place and removes one', () => {
    const img = (id: string) => ({ imageId: `i${id}`, fileName: `${id}.png`, itemId: id });
    let s = wizardReducer(initialState(), { type: 'linkResult', index: 0, image: img('1'), found: [], flags: [] });
    s = wizardReducer(s, { type: 'linkResult', index: 0, image: img('2'), found: [], flags: [{ code: 'missing', message: 'P1 was not found' }] });
    s = wizardReducer(s, { type: 'linkResult', index: 0, image: img('3'), found: [], flags: [] });
    expect(s.chain.links[0].images.map((i) => i.image.itemId)).toEqual(['1', '2', '3']);
    expect(s.chain.links[0].images.filter(unusable).map((i) => i.image.itemId)).toEqual(['2']);
    s = wizardReducer(s, { type: 'linkResult', index: 0, image: img('4'), found: [], flags: [], replaces: '2' });
    expect(s.chain.links[0].images.map((i) => i.image.itemId)).toEqual(['1', '4', '3']);
    s = wizardReducer(s, { type: 'clearLink', index: 0, itemId: '1' });
    expect(s.chain.links[0].images.map((i) => i.image.itemId)).toEqual(['4', '3']);
    s = wizardReducer(s, { type: 'linkDetections', index: 0, imageId: 'i3', found: [{ plate: 'P0', corners: 9, rms_px: 0.1 }], flags: [] });
    expect(s.chain.links[0].images[1].detected).toBe(true);
    expect(s.chain.links[0].images[0].detected).toBe(true);
  });

  it('renames the nests and keeps typed readings', () => {
    let s = wizardReducer(initialState(), { type: 'setTracker', nest: 'r', value: ['1', '2', '3'] });
    s = wizardReducer(s, { type: 'setNestNames', names: ['r', 'g', 'b', 'w', 'r'] });
    expect(s.nests.names).toEqual(['r', 'g', 'b', 'w']);
    expect(s.nests.tracker.r).toEqual(['1', '2', '3']);
    expect(s.nests.tracker.w).toEqual(['', '', '']);
  });

  it('imports tracker readings with the chosen unit', () => {
    const s = wizardReducer(initialState(), {
      type: 'setTrackerAll', unit: 'm',
      values: { r: ['1', '2', '3'], g: ['1.1', '2', '3'], b: ['1', '2.1', '3'] },
    });
    expect(s.nests.trackerUnit).toBe('m');
    expect(trackerMm(s)).toEqual({ r: [1000, 2000, 3000], g: [1100, 2000, 3000], b: [1000, 2100, 3000] });
  });

  it('adds captures and shots inheriting the pose kind', () => {
    let s = run([{ type: 'addCapture', plate: 'P1', camera: 'robot' }]);
    const id = s.captures[0].id;
    s = wizardReducer(s, { type: 'setCapture', id, patch: { pose: { kind: 'matrix', matrix: '1 0 0 0 0 1 0 0 0 0 1 0', unit: 'm' } } });
    s = wizardReducer(s, { type: 'addCapture', plate: 'P1', camera: 'robot' });
    expect(s.captures[1].pose.kind).toBe('matrix');
    s = wizardReducer(s, { type: 'removeCapture', id });
    expect(s.captures).toHaveLength(1);
    s = run([{ type: 'addShot' }, { type: 'addShot' }], s);
    expect(s.evaluation.shots).toHaveLength(2);
    s = wizardReducer(s, { type: 'setShot', id: s.evaluation.shots[0].id, patch: { point: [10.5, 20.25] } });
    expect(s.evaluation.shots[0].point).toEqual([10.5, 20.25]);
  });

  it('stereo taps per image and nest', () => {
    let s = run([
      { type: 'setNestMode', mode: 'stereo' },
      { type: 'addStereoImage', image: { imageId: 'a', fileName: 'a.png' } },
      { type: 'addStereoImage', image: { imageId: 'a', fileName: 'a.png' } },
      { type: 'addStereoImage', image: { imageId: 'b', fileName: 'b.png' } },
      { type: 'setStereoTap', imageId: 'a', nest: 'r', point: [100, 200] },
    ]);
    expect(s.nests.stereo.images).toHaveLength(2);
    expect(s.nests.stereo.images[0].taps.r).toEqual([100, 200]);
    expect(stepStatus(s, 2).missing).toContain('tap nest r in two or more images');
    s = wizardReducer(s, { type: 'removeStereoImage', imageId: 'a' });
    expect(s.nests.stereo.images.map((i) => i.image.imageId)).toEqual(['b']);
  });

  it('a read-only session ignores input changes but navigates', () => {
    const s = { ...initialState(), readOnly: true };
    expect(wizardReducer(s, { type: 'setTracker', nest: 'r', value: ['1', '2', '3'] })).toBe(s);
    expect(wizardReducer(s, { type: 'goto', step: 3 }).step).toBe(3);
  });
});

describe('conversion and step status', () => {
  it('set-up is complete once robot, cameras and plates are valid and saved', () => {
    expect(stepStatus(initialState(), 0).done).toBe(false);
    const s = setUp();
    expect(setupProblems(s)).toEqual([]);
    expect(stepStatus(s, 0)).toEqual({ done: true, missing: [] });
  });

  it('flags clashing plate ids and bad plate geometry', () => {
    const s = wizardReducer(setUp(), { type: 'setPlate', name: 'P1', patch: { firstId: '10' } });
    expect(setupProblems(s).map((e) => e.message)).toEqual(['marker ids of P0 and P1 overlap: plates in one image must not share ids']);
    expect(() => plateSpec({ ...s.setup.plates[0], markerMm: '20' })).toThrow(/smaller/);
    expect(() => plateSpec({ ...s.setup.plates[0], dictionary: 'DICT_4X4_50', firstId: '30' })).toThrow(/exceed/);
  });

  it('builds camera and plate specs for the service', () => {
    const c = cameraSpec(setUp().setup.cameras[0]);
    expect(c.K).toEqual([[3428.57, 0, 2567.5], [0, 3428.57, 1927.5], [0, 0, 1]]);
    expect(c.dist).toHaveLength(5);
    expect(() => cameraSpec({ ...setUp().setup.cameras[0], dist: '1 2 3' })).toThrow(/OpenCV accepts/);
    expect(plateSpec(initialState().setup.plates[1])).toEqual({
      kind: 'charuco', squares: [10, 7], square_mm: 15, marker_mm: 11, dictionary: 'DICT_5X5_1000', first_marker_id: 35, legacy_pattern: false,
    });
  });

  it('converts robot poses to mm and degrees', () => {
    expect(robotPose({ kind: 'reflector_yaw', reflector: ['1.5', '0', '-0.25'], unit: 'm', yaw: String(Math.PI / 2), angleUnit: 'rad' }, 'p'))
      .toEqual({ reflector_tcs: [1500, 0, -250], yaw_deg: 90 });
    expect(robotPose({ kind: 'reflector_yaw', reflector: ['1', '2', '3'], unit: 'mm', yaw: '10', angleUnit: 'deg', imu: true }, 'p'))
      .toEqual({ reflector_tcs: [1, 2, 3], imu_yaw_deg: 10 });
    const H = robotPose({ kind: 'matrix', matrix: '0 -1 0 1\n1 0 0 2\n0 0 1 3', unit: 'm' }, 'p');
    expect(H).toEqual({ H_tcs_rcs: [[0, -1, 0, 1000], [1, 0, 0, 2000], [0, 0, 1, 3000], [0, 0, 0, 1]] });
    expect(() => robotPose({ kind: 'matrix', matrix: '2 0 0 0 0 1 0 0 0 0 1 0', unit: 'mm' }, 'p')).toThrow(/rigid/);
    expect(() => robotPose({ kind: 'reflector_yaw', reflector: ['1', '', '3'], unit: 'mm', yaw: '0', angleUnit: 'deg' }, 'p')).toThrow(/Y must/);
  });

  it('nest step needs an explicit tracker unit', () => {
    let s = run([
      { type: 'setCertificate', nest: 'r', value: ['20', '20', '-5'] },
      { type: 'setCertificate', nest: 'g', value: ['140', '20', '-5'] },
      { type: 'setCertificate', nest: 'b', value: ['80', '130', '-5'] },
      { type: 'setTracker', nest: 'r', value: ['1', '2', '3'] },
      { type: 'setTracker', nest: 'g', value: ['1', '2', '3'] },
      { type: 'setTracker', nest: 'b', value: ['1', '2', '3'] },
    ]);
    expect(stepStatus(s, 2).missing).toEqual(['choose the unit of the tracker readings', 'tracker reading of nest r', 'tracker reading of nest g', 'tracker reading of nest b']);
    s = wizardReducer(s, { type: 'setTrackerUnit', unit: 'mm' });
    expect(stepStatus(s, 2).done).toBe(true);
  });

  it('evaluation is optional but must be complete once started', () => {
    let s = initialState();
    expect(stepStatus(s, 4).done).toBe(true);
    s = wizardReducer(s, { type: 'addShot' });
    expect(stepStatus(s, 4).missing).toContain('tap the reference point in shot 1');
  });
});

describe('drafts', () => {
  beforeEach(() => localStorage.clear());
  it('survive a reload, per session', () => {
    const s = run([{ type: 'setTracker', nest: 'g', value: ['7', '8', '9'] }, { type: 'goto', step: 2 }], setUp());
    saveDraft(s);
    const back = loadDraft('s1');
    expect(back?.nests.tracker.g).toEqual(['7', '8', '9']);
    expect(back?.step).toBe(2);
    expect(loadDraft('other')).toBeNull();
  });
  it('move from the new-session key to the session key', () => {
    saveDraft(wizardReducer(initialState(), { type: 'setRobot', name: 'X' }));
    adoptNewDraft('s9');
    expect(loadDraft(null)).toBeNull();
    expect(loadDraft('s9')?.setup.robotName).toBe('X');
    expect(loadDraft('s9')?.sessionId).toBe('s9');
  });
  it('ignore corrupt drafts', () => {
    localStorage.setItem('chaincal.draft.bad', '{not json');
    expect(loadDraft('bad')).toBeNull();
  });
});

describe('unit switch', () => {
  it('keeps the numbers; convertUnit converts them from the old unit', async () => {
    const { wizardReducer, initialState, convertText } = await import('./wizard');
    let s = initialState();
    s = wizardReducer(s, { type: 'setReference', value: ['66.52', '', 'x'], unit: 'mm' });
    s = wizardReducer(s, { type: 'setReference', value: s.evaluation.reference, unit: 'm' });
    expect(s.evaluation.reference).toEqual(['66.52', '', 'x']);
    s = wizardReducer(s, { type: 'convertUnit', target: 'reference', from: 'mm', to: 'm' });
    expect(s.evaluation.reference).toEqual(['0.06652', '', 'x']);
    expect(convertText('66.52', 'deg', 'rad')).toBe(String(Number(((66.52 * Math.PI) / 180).toPrecision(12))));
  });
});

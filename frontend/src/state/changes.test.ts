import { describe, expect, it } from 'vitest';
import { ApiError } from '../api/client';
import type { components } from '../api/schema';
import detailJson from './__fixtures__/session-detail.json';
import { describeChanges, isStale, staleNotice } from './changes';

type Detail = components['schemas']['SessionDetail'];
const detail = detailJson as unknown as Detail;

describe('describeChanges', () => {
  it('names what another tablet removed, added and edited', () => {
    const [c1, c2, c3] = detail.captures;
    const after: Detail = {
      ...detail,
      captures: [{ ...c2, index: 0, robot_pose: { ...c2.robot_pose, yaw_deg: 1.5 } }, { ...c3, index: 1 }, { ...c1, id: 999, index: 2, filename: 'robot/09.png' }],
    };
    expect(describeChanges(detail, after)).toEqual([
      `capture removed: ${c1.filename.split('/').pop()}`, 'capture added: 09.png', `capture changed: ${c2.filename.split('/').pop()}`,
    ]);
    expect(describeChanges(detail, detail)).toEqual([]);
  });
  it('notices a nest reading entered again', () => {
    const r = detail.object.tracker_nests[0];
    const after: Detail = { ...detail, object: { ...detail.object, tracker_nests: [...detail.object.tracker_nests, { ...r, id: r.id + 1000 }] } };
    expect(describeChanges(detail, after)).toEqual([`tracker reading entered again: nest ${r.point_name}`]);
  });
  it('tells a stale refusal from other refusals', () => {
    expect(isStale(new ApiError(409, 'gone', 'expected_id'))).toBe(true);
    expect(isStale(new ApiError(409, 'gone', 'replaces'))).toBe(true);
    expect(isStale(new ApiError(409, 'finalised', 'session_id'))).toBe(false);
    expect(isStale(new Error('x'))).toBe(false);
    expect(staleNotice('remove capture 2 (02.png)', ['capture removed: 01.png'])).toMatch(/^Not done: remove capture 2 \(02\.png\)\..*Changed since: capture removed: 01\.png\./);
  });
});

import { describe, expect, it } from 'vitest';
import { csrfFromCookie, errorMessage, url } from './client';

describe('errorMessage', () => {
  it('reads FastAPI and chaincal error bodies', () => {
    expect(errorMessage(404, { detail: 'session 9 not found' }, 'x').message).toBe('session 9 not found');
    expect(errorMessage(422, { detail: [{ loc: ['body', 'robot', 'reflector_rcs'], msg: 'field required' }] }, 'x'))
      .toEqual({ message: 'robot reflector rcs: field required', field: 'robot.reflector_rcs' });
    expect(errorMessage(415, { detail: { message: 'not a PNG, JPEG, TIFF or BMP image', field: 'file' } }, 'x').message)
      .toBe('not a PNG, JPEG, TIFF or BMP image');
    expect(errorMessage(409, { detail: { message: 'the session is incomplete', missing: ['captures', 'tracker.nests'] } }, 'x').message)
      .toBe('the session is incomplete (missing: captures; tracker.nests)');
    expect(errorMessage(409, { detail: { message: 'incomplete', field: null, missing: [{ field: 'captures', message: 'no robot capture yet' }] } }, 'x').message)
      .toBe('incomplete (missing: no robot capture yet)');
    expect(errorMessage(500, null, 'Internal Server Error').message).toBe('Internal Server Error (HTTP 500)');
    expect(errorMessage(400, 'plain text', 'x').message).toBe('plain text');
  });
  it('says it in words: no routes, no raw field names', () => {
    expect(errorMessage(409, { detail: { message: 'no result yet: run the session first (POST /api/sessions/3/run)', field: 'session_id' } }, 'x'))
      .toEqual({ message: 'no result yet: run the session first (Run)', field: 'session_id' });
    expect(errorMessage(409, { detail: { message: 'finalised; create a new revision with POST /api/sessions/3/revisions', field: 'session_id' } }, 'x').message)
      .toBe('finalised; create a new revision with New revision');
    expect(errorMessage(403, { detail: { message: 'olga has role operator; POST /api/sessions/{session_id}/finalise needs reviewer or admin', field: 'role', role: 'operator', required: ['reviewer', 'admin'] } }, 'x').message)
      .toBe('You are signed in as operator; this needs reviewer or admin (reviewers sign off; operators edit).');
    expect(errorMessage(404, { detail: { message: 'no image with id 7', field: 'image_id' } }, 'x').message).toBe('no image with id 7');
    expect(errorMessage(422, { detail: { message: 'must be finite', field: 'captures[2].robot_pose' } }, 'x').message).toBe('capture 3 robot pose: must be finite');
  });
  it('builds query strings', () => {
    expect(url('/api/images/3/crop', { x: 1, y: 2, w: undefined, scale: 4 })).toBe('/api/images/3/crop?x=1&y=2&scale=4');
  });
});

describe('csrf', () => {
  it('reads the chaincal_csrf cookie', () => {
    expect(csrfFromCookie('a=1; chaincal_csrf=abc%3D; b=2')).toBe('abc=');
    expect(csrfFromCookie('a=1')).toBeNull();
  });
});

import { describe, expect, it } from 'vitest';
import { parsePixelCsv } from './EvaluationEntry';

describe('pixel coordinates from CSV', () => {
  it('reads "shot, x, y" (shot from 1), skips a header and comments', () => {
    const r = parsePixelCsv('shot,x,y\n# a comment\n2, 100.5, 200.25\n1;10;20\n');
    expect(r.errors).toEqual([]);
    expect(r.rows).toEqual([{ shot: 1, point: [100.5, 200.25] }, { shot: 0, point: [10, 20] }]);
  });
  it('reads "x, y" lines in shot order', () => {
    expect(parsePixelCsv('10 20\n30\t40').rows).toEqual([{ shot: 0, point: [10, 20] }, { shot: 1, point: [30, 40] }]);
  });
  it('reads ";" separated lines with decimal commas, as the tracker import does', () => {
    const r = parsePixelCsv('shot;x;y\n1; 101,5; 202,25\n2;-3,75;4\n');
    expect(r.errors).toEqual([]);
    expect(r.rows).toEqual([{ shot: 0, point: [101.5, 202.25] }, { shot: 1, point: [-3.75, 4] }]);
  });
  it('names the bad lines', () => {
    const r = parsePixelCsv('1, 2, 3\nfoo, 3\n1 2 3 4');
    expect(r.rows).toEqual([{ shot: 0, point: [2, 3] }]);
    expect(r.errors).toEqual(['line 2: "foo, 3" is not "shot, x, y" or "x, y"', 'line 3: give "shot, x, y" (shot from 1) or "x, y"']);
  });
});

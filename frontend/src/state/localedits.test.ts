import { describe, expect, it } from 'vitest';
import { localEdits } from './localedits';
import { initialState, type WizardState } from './wizard';

const base = (): WizardState => {
  const s = initialState();
  return { ...s, sessionId: '1', nests: { ...s.nests, names: ['N1', 'N2'], tracker: { N1: ['1', '2', '3'], N2: ['4', '5', '6'] }, trackerUnit: 'mm' } };
};

describe('localEdits', () => {
  it('names what the draft shows in place of the stored values', () => {
    const stored = base();
    expect(localEdits(stored, stored)).toEqual([]);
    const shown = { ...stored, nests: { ...stored.nests, tracker: { ...stored.nests.tracker, N2: ['4', '5', '7'] as [string, string, string] } } };
    expect(localEdits(stored, shown)).toEqual(['tracker readings of nests N2']);
  });
  it('the same values in another unit are not an edit', () => {
    const stored = base();
    const shown = { ...stored, nests: { ...stored.nests, tracker: { N1: ['0.001', '0.002', '0.003'], N2: ['0.004', '0.005', '0.006'] } as Record<string, [string, string, string]>, trackerUnit: 'm' as const } };
    expect(localEdits(stored, shown)).toEqual([]);
  });
});

import { describe, expect, it } from 'vitest';
import { permissions, roleBlock } from './roles';

describe('permissions', () => {
  it('operators edit, reviewers sign off, admins and open mode do both', () => {
    const op = permissions({ authenticated: true, open_mode: false, role: 'operator' });
    expect([op.edit, op.signOff]).toEqual([true, false]);
    expect(roleBlock(op, 'signOff')).toBe('you are signed in as operator: reviewers sign off; operators edit');
    const rv = permissions({ authenticated: true, open_mode: false, role: 'reviewer' });
    expect([rv.edit, rv.signOff]).toEqual([false, true]);
    expect(roleBlock(rv, 'edit')).toMatch(/reviewer: reviewers sign off; operators edit/);
    const ad = permissions({ authenticated: true, open_mode: false, role: 'admin' });
    expect([ad.edit, ad.signOff]).toEqual([true, true]);
    const open = permissions({ authenticated: true, open_mode: true, role: null });
    expect([open.edit, open.signOff, open.role]).toEqual([true, true, null]);
  });
});

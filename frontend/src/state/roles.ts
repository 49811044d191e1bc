/** What the signed-in person may do, from their role (the service checks it again on every
 * request): operators (and admins) edit, reviewers (and admins) sign off. A control the role may
 * not use is hidden or disabled with ROLE_REASON, never refused only after a tap. */
import { createContext, useContext } from 'react';
import type { Me } from '../api/service';

export const ROLE_REASON = 'reviewers sign off; operators edit';

export interface Permissions {
  /** The role shown to the person ("operator", "reviewer", "admin"), null in open mode. */
  role: string | null;
  /** Change a session's inputs, import, create, run, revise. */
  edit: boolean;
  /** Finalise (sign off) a result. */
  signOff: boolean;
}

/** Permissions of `me` (GET /api/auth/me). Open single-user mode acts as the local admin. */
export function permissions(me: Pick<Me, 'authenticated' | 'open_mode' | 'role'> | null): Permissions {
  if (!me || !me.authenticated) return { role: null, edit: false, signOff: false };
  const role = me.open_mode ? 'admin' : (me.role ?? 'admin');
  return { role: me.open_mode ? null : role, edit: role === 'operator' || role === 'admin', signOff: role === 'reviewer' || role === 'admin' };
}

/** Why a control is off for this role (null: allowed). */
export function roleBlock(p: Permissions, need: 'edit' | 'signOff'): string | null {
  if (p[need]) return null;
  return `you are signed in as ${p.role ?? 'a guest'}: ${ROLE_REASON}`;
}

const ALL: Permissions = { role: null, edit: true, signOff: true };
export const PermissionsContext = createContext<Permissions>(ALL);
export function usePermissions(): Permissions {
  return useContext(PermissionsContext);
}

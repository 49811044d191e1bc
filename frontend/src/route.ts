/** Hash routes (the service serves one index.html at "/"):
 *   #/                      sessions list
 *   #/new                   a new session (step 0)
 *   #/s/{id}/{step}         a session at a step (0..5)
 *   #/s/{id}/{step}?view=1  read-only review of a session
 *   #/studies               studies: list and create
 *   #/studies/{id}          one study: precision and accuracy tables, scatters
 *   #/planner               the chain-design planner
 *   #/robots/{id}           one robot's history: its calibrations and the drift of H_ccs_rcs */
import { useEffect, useState } from 'react';
import type { StepIndex } from './state/wizard';

export type Route =
  | { page: 'list' }
  | { page: 'new' }
  | { page: 'session'; id: string; step: StepIndex; view: boolean }
  | { page: 'studies' }
  | { page: 'study'; id: string }
  | { page: 'planner' }
  | { page: 'robot'; id: string };

export function parseRoute(hash: string): Route {
  const h = hash.replace(/^#/, '');
  const [path, query = ''] = h.split('?');
  const parts = path.split('/').filter(Boolean);
  if (parts[0] === 'new') return { page: 'new' };
  if (parts[0] === 'studies') return parts[1] ? { page: 'study', id: decodeURIComponent(parts[1]) } : { page: 'studies' };
  if (parts[0] === 'planner') return { page: 'planner' };
  if (parts[0] === 'robots' && parts[1]) return { page: 'robot', id: decodeURIComponent(parts[1]) };
  if (parts[0] === 's' && parts[1]) {
    const n = Number(parts[2] ?? 0);
    const step = (Number.isInteger(n) && n >= 0 && n <= 5 ? n : 0) as StepIndex;
    return { page: 'session', id: decodeURIComponent(parts[1]), step, view: /(^|&)view=1(&|$)/.test(query) };
  }
  return { page: 'list' };
}

export function routeHash(r: Route): string {
  if (r.page === 'list') return '#/';
  if (r.page === 'new') return '#/new';
  if (r.page === 'studies') return '#/studies';
  if (r.page === 'study') return `#/studies/${encodeURIComponent(r.id)}`;
  if (r.page === 'planner') return '#/planner';
  if (r.page === 'robot') return `#/robots/${encodeURIComponent(r.id)}`;
  return `#/s/${encodeURIComponent(r.id)}/${r.step}${r.view ? '?view=1' : ''}`;
}

export function navigate(r: Route, replace = false): void {
  const h = routeHash(r);
  if (replace) history.replaceState(null, '', h);
  else if (location.hash !== h) location.hash = h;
  window.dispatchEvent(new HashChangeEvent('hashchange'));
}

export function useRoute(): Route {
  const [route, setRoute] = useState(() => parseRoute(location.hash));
  useEffect(() => {
    const on = () => setRoute(parseRoute(location.hash));
    window.addEventListener('hashchange', on);
    return () => window.removeEventListener('hashchange', on);
  }, []);
  return route;
}

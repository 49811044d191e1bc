/** A small fetch wrapper for the service's /api. Every refusal of the service is a 4xx JSON body
 * naming the field and what would be accepted; ApiError carries that message to the screen as is. */

export class ApiError extends Error {
  constructor(public status: number, message: string, public field: string | null = null, public body: unknown = null) {
    super(message);
  }
}

/** A field path of the API in words for the operator: "captures[2].robot_pose" -> "capture 3 robot
 * pose", "session_id" -> "session" (the path itself stays in ApiError.field for the highlight). */
export function fieldWords(field: string): string {
  return field.split('.').map((part) => part
    .replace(/\[(\d+)\]/g, (_, n: string) => ` ${Number(n) + 1}`)
    .replace(/_id$/, '')
    .replace(/^(\w+?)s (\d+)$/, '$1 $2')
    .replace(/_/g, ' ')).join(' ');
}

const ROUTE_WORDS: [RegExp, string][] = [
  [/\/run$/, 'Run'],
  [/\/revisions$/, 'New revision'],
  [/\/auth\/login$/, 'the login'],
  [/\/finalise$/, 'Finalise'],
];

/** A service message meant for API clients, in the wizard's words: a route ("POST
 * /api/sessions/3/run") becomes the button that makes that request. */
export function inWords(message: string): string {
  return message
    .replace(/\s*\((?:GET|POST|PUT|PATCH|DELETE) (\/api\/[^\s)]*)\)/g, (_, path: string) => {
      const w = ROUTE_WORDS.find(([re]) => re.test(path));
      return w ? ` (${w[1]})` : '';
    })
    .replace(/(?:with )?(?:GET|POST|PUT|PATCH|DELETE) (\/api\/[^\s),;]*)/g, (_, path: string) => {
      const w = ROUTE_WORDS.find(([re]) => re.test(path));
      return w ? `with ${w[1]}` : 'in the wizard';
    });
}

/** Turn a service error body into one line for the operator. Accepts FastAPI's {"detail": str},
 * {"detail": [{"loc": [...], "msg": ...}]} (422), and {"detail"|"error": {"message", "field"}}. */
export function errorMessage(status: number, body: unknown, fallback: string): { message: string; field: string | null } {
  const pickField = (o: Record<string, unknown>): string | null => {
    const f = o.field ?? o.path ?? (Array.isArray(o.loc) ? (o.loc as unknown[]).filter((x) => x !== 'body').join('.') : null);
    return typeof f === 'string' && f ? f : null;
  };
  const fromObj = (o: Record<string, unknown>): { message: string; field: string | null } | null => {
    const raw = o.message ?? o.msg ?? o.detail ?? o.error;
    if (typeof raw === 'string') {
      const field = pickField(o);
      // A role refusal: who is signed in, and who may.
      if (field === 'role' && typeof o.role === 'string' && Array.isArray(o.required)) {
        return { message: `You are signed in as ${o.role}; this needs ${(o.required as string[]).join(' or ')} (reviewers sign off; operators edit).`, field };
      }
      const msg = inWords(raw);
      const words = field ? fieldWords(field) : null;
      const extra: string[] = [];
      if (Array.isArray(o.missing) && o.missing.length) {
        const items = (o.missing as unknown[]).map((m) => (m && typeof m === 'object' ? String((m as Record<string, unknown>).message ?? (m as Record<string, unknown>).field ?? '') : String(m)));
        extra.push(`missing: ${items.filter(Boolean).join('; ')}`);
      }
      if (typeof o.accepted === 'string') extra.push(`accepted: ${o.accepted}`);
      const file = typeof o.file === 'string' && o.file ? `${o.file}: ` : '';
      const named = !words || msg.includes(field!) || msg.toLowerCase().includes(words.toLowerCase()) || ['session', 'image', 'file', 'role', 'authorization'].includes(words);
      const text = `${file}${named ? '' : `${words}: `}${msg}${extra.length ? ` (${extra.join('; ')})` : ''}`;
      return { message: text, field };
    }
    if (raw && typeof raw === 'object') return fromAny(raw);
    return null;
  };
  const fromAny = (b: unknown): { message: string; field: string | null } | null => {
    if (typeof b === 'string' && b.trim()) return { message: b.trim(), field: null };
    if (Array.isArray(b) && b.length) {
      const parts = b.map((x) => (x && typeof x === 'object' ? fromObj(x as Record<string, unknown>) : null)).filter(Boolean) as { message: string; field: string | null }[];
      if (parts.length) return { message: parts.map((p) => p.message).join('; '), field: parts[0].field };
    }
    if (b && typeof b === 'object') return fromObj(b as Record<string, unknown>);
    return null;
  };
  return fromAny(body) ?? { message: `${fallback} (HTTP ${status})`, field: null };
}

export interface RequestOptions {
  method?: string;
  json?: unknown;
  form?: FormData;
  signal?: AbortSignal;
  query?: Record<string, string | number | boolean | undefined | null>;
}

export function url(path: string, query?: RequestOptions['query']): string {
  const q = query
    ? Object.entries(query).filter(([, v]) => v !== undefined && v !== null && v !== '').map(([k, v]) => `${encodeURIComponent(k)}=${encodeURIComponent(String(v))}`).join('&')
    : '';
  return q ? `${path}?${q}` : path;
}

/** The CSRF token of a browser login: the service sets it in the readable chaincal_csrf cookie
 * (and answers it on login); every state-changing request echoes it in X-CSRF-Token. */
let csrfToken: string | null = null;
export function setCsrfToken(t: string | null): void {
  csrfToken = t;
}
export function csrfFromCookie(cookie: string = typeof document !== 'undefined' ? document.cookie : ''): string | null {
  const m = cookie.split(/;\s*/).find((c) => c.startsWith('chaincal_csrf='));
  return m ? decodeURIComponent(m.slice('chaincal_csrf='.length)) : null;
}

/** Called when the service answers 401 (a login is needed or has expired). */
let onUnauthorized: (() => void) | null = null;
export function setUnauthorizedHandler(f: (() => void) | null): void {
  onUnauthorized = f;
}

/** The one line an operator sees for any error: the service's message (in words), or the
 * error's own message. */
export function messageOf(e: unknown): string {
  return e instanceof Error ? e.message : String(e);
}

/** Whether the service answered the latest request (false: a network error, the tablet or the
 * service is offline). Listeners hear every change; the wizard's connection banner uses it. */
let reachable = true;
const connectionListeners = new Set<(up: boolean) => void>();
export function serviceReachable(): boolean {
  return reachable;
}
export function onConnectionChange(f: (up: boolean) => void): () => void {
  connectionListeners.add(f);
  return () => connectionListeners.delete(f);
}
function setReachable(up: boolean): void {
  if (up === reachable) return;
  reachable = up;
  for (const f of connectionListeners) f(up);
}
/** A refusal because the service could not be reached (no answer at all). */
export function isUnreachable(e: unknown): boolean {
  return e instanceof ApiError && e.status === 0;
}

export async function request<T>(path: string, opts: RequestOptions = {}): Promise<T> {
  const method = opts.method ?? (opts.json !== undefined || opts.form ? 'POST' : 'GET');
  const init: RequestInit = { method, signal: opts.signal, credentials: 'same-origin', headers: { Accept: 'application/json' } };
  if (method !== 'GET' && method !== 'HEAD') {
    const t = csrfFromCookie() ?? csrfToken;
    if (t) (init.headers as Record<string, string>)['X-CSRF-Token'] = t;
  }
  if (opts.json !== undefined) {
    init.body = JSON.stringify(opts.json);
    (init.headers as Record<string, string>)['Content-Type'] = 'application/json';
  } else if (opts.form) {
    init.body = opts.form;
  }
  let res: Response;
  try {
    res = await fetch(url(path, opts.query), init);
  } catch (e) {
    if ((e as Error).name === 'AbortError') throw e;
    setReachable(false);
    throw new ApiError(0, 'The service cannot be reached: check the tablet\'s connection. Your entries are kept on this tablet.');
  }
  setReachable(true);
  const text = await res.text();
  let body: unknown = null;
  if (text) {
    try {
      body = JSON.parse(text);
    } catch {
      body = text;
    }
  }
  if (!res.ok) {
    if (res.status === 401 && onUnauthorized && !path.startsWith('/api/auth/')) onUnauthorized();
    const { message, field } = errorMessage(res.status, body, res.statusText || 'request refused');
    throw new ApiError(res.status, message, field, body);
  }
  return body as T;
}

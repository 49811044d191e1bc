/** Who is using the wizard. With no accounts on the service and a local browser (open single-user
 * mode) nothing is asked; otherwise a login (name, password) sets the service's session cookie and
 * the CSRF token that every change sends back. */
import { useCallback, useEffect, useState, type ReactNode } from 'react';
import { ApiError, setCsrfToken, setUnauthorizedHandler, messageOf } from '../api/client';
import { api, type Me } from '../api/service';
import { Card, Msg, TextField } from './ui';

export function useAuth() {
  const [me, setMe] = useState<Me | null>(null);
  const [error, setError] = useState<string | null>(null);
  const load = useCallback(async () => {
    try {
      const m = await api.me();
      setCsrfToken(m.csrf_token ?? null);
      setMe(m);
      setError(null);
    } catch (e) {
      // An older service without /api/auth: act as open mode.
      if (e instanceof ApiError && e.status === 404) setMe({ authenticated: true, open_mode: true, csrf_header: 'X-CSRF-Token' } as Me);
      else setError(messageOf(e));
    }
  }, []);
  useEffect(() => {
    void load();
    setUnauthorizedHandler(() => setMe((m) => (m ? { ...m, authenticated: false } : m)));
    return () => setUnauthorizedHandler(null);
  }, [load]);
  return { me, error, reload: load, setMe };
}

export function LoginGate(props: { children: ReactNode; auth: ReturnType<typeof useAuth> }) {
  const { me, error, setMe } = props.auth;
  const [name, setName] = useState('');
  const [password, setPassword] = useState('');
  const [msg, setMsg] = useState<string | null>(null);
  const [busy, setBusy] = useState(false);
  if (error) return <Msg kind="error" testid="auth-error">{error}</Msg>;
  if (!me) return <p className="muted">Connecting to the service…</p>;
  if (me.authenticated) return <>{props.children}</>;
  return (
    <div style={{ maxWidth: 480, margin: '2rem auto' }} data-testid="screen-login">
      <Card title="Log in">
        <form
          onSubmit={async (e) => {
            e.preventDefault();
            setMsg(null);
            setBusy(true);
            try {
              const m = await api.login(name, password);
              setCsrfToken(m.csrf_token ?? null);
              setMe(m);
            } catch (err) {
              setMsg(messageOf(err));
            } finally {
              setBusy(false);
            }
          }}
        >
          <TextField label="Name" value={name} testid="login-name" onChange={setName} />
          <label className="field">
            <span className="lbl">Password</span>
            <input type="password" value={password} data-testid="login-password" autoComplete="current-password" onChange={(e) => setPassword(e.target.value)} />
          </label>
          {msg && <Msg kind="error" testid="login-error">{msg}</Msg>}
          <button type="submit" className="btn primary" data-testid="login-submit" disabled={busy || !name || !password} style={{ marginTop: '0.6rem' }}>
            {busy ? 'Logging in…' : 'Log in'}
          </button>
        </form>
      </Card>
    </div>
  );
}

import { useEffect, useRef } from 'react';
import { ConnectionBanner, useReachable } from './components/Connection';
import { navigate, useRoute } from './route';
import { WizardProvider, useWizard } from './state/context';
import { trueStepStatus } from './state/truth';
import { STEPS, type StepIndex } from './state/wizard';
import { SessionsList } from './screens/SessionsList';
import { SetupStep } from './screens/SetupStep';
import { ChainStep } from './screens/ChainStep';
import { NestsStep } from './screens/NestsStep';
import { CaptureStep } from './screens/CaptureStep';
import { EvaluationStep } from './screens/EvaluationStep';
import { ResultStep } from './screens/ResultStep';
import { StudiesPage, StudyPage } from './screens/StudiesPage';
import { PlannerPage } from './screens/PlannerPage';
import { RobotHistoryPage } from './screens/RobotHistory';
import { Msg } from './components/ui';
import { LoginGate, useAuth } from './components/Login';
import { api } from './api/service';
import { PermissionsContext, ROLE_REASON, permissions, usePermissions } from './state/roles';

export function App() {
  const route = useRoute();
  const auth = useAuth();
  const me = auth.me;
  const perms = permissions(me);
  return (
    <PermissionsContext.Provider value={perms}>
    <div className="app">
      <header className="topbar">
        <a className="brand" href="#/" data-testid="nav-home">
          <svg width="26" height="26" viewBox="0 0 32 32" aria-hidden="true"><circle cx="9" cy="16" r="5" fill="#2e9e4f" /><circle cx="16" cy="16" r="5" fill="#e04040" /><circle cx="23" cy="16" r="5" fill="#4a86f0" /></svg>
          chaincal
        </a>
        <span className="session-name" data-testid="topbar-session">
          {route.page === 'session' ? `Session ${route.id}${route.view ? ' (read-only)' : ''}` : route.page === 'new' ? 'New calibration'
            : route.page === 'studies' || route.page === 'study' ? 'Studies' : route.page === 'planner' ? 'Planner'
            : route.page === 'robot' ? 'Robot history' : 'Calibrations'}
        </span>
        {me?.authenticated && me.via === 'session' && (
          <>
            <span className="small" data-testid="user-name">{me.name} ({me.role})</span>
            <button type="button" className="btn" data-testid="logout" onClick={async () => { await api.logout().catch(() => undefined); await auth.reload(); }}>Log out</button>
          </>
        )}
        {me?.authenticated && (
          <nav className="topnav" aria-label="Pages">
            <a className="btn" href="#/studies" data-testid="nav-studies" aria-current={route.page === 'studies' || route.page === 'study' ? 'page' : undefined}>Studies</a>
            <a className="btn" href="#/planner" data-testid="nav-planner" aria-current={route.page === 'planner' ? 'page' : undefined}>Planner</a>
          </nav>
        )}
        {route.page !== 'new' && me?.authenticated && perms.edit && (
          <a className="btn" href="#/new" data-testid="nav-new">New calibration</a>
        )}
      </header>
      <main className="main">
        <ConnectionBanner />
        <LoginGate auth={auth}>
        {route.page === 'list' && <SessionsList />}
        {route.page === 'studies' && <StudiesPage />}
        {route.page === 'study' && <StudyPage key={route.id} id={route.id} />}
        {route.page === 'planner' && <PlannerPage />}
        {route.page === 'robot' && <RobotHistoryPage key={route.id} id={route.id} />}
        {route.page === 'new' && (
          <WizardProvider key="new" sessionId={null} step={0} view={false}>
            <Wizard />
          </WizardProvider>
        )}
        {route.page === 'session' && (
          <WizardProvider key={`${route.id}-${route.view}`} sessionId={route.id} step={route.step} view={route.view}>
            <Wizard />
          </WizardProvider>
        )}
        </LoginGate>
      </main>
    </div>
    </PermissionsContext.Provider>
  );
}

function go(sessionId: string | null, step: StepIndex, view: boolean) {
  if (!sessionId) navigate({ page: 'new' });
  else navigate({ page: 'session', id: sessionId, step, view });
}

function Stepper() {
  const { state, detail } = useWizard();
  return (
    <nav aria-label="Calibration steps">
      <ol className="stepper" data-testid="stepper">
        {STEPS.map((s, i) => {
          const st = trueStepStatus(state, i as StepIndex, detail);
          const reachable = !!state.sessionId || i === 0;
          const mark = st.failing.length ? '!' : st.skipped ? '–' : st.done && (i !== 0 || state.sessionId) ? '✓' : String(i);
          return (
            <li key={s.key} className={st.failing.length ? 'failing' : st.skipped ? 'skipped' : st.done && (i !== 0 || state.sessionId) ? 'done' : ''}>
              <button
                type="button"
                aria-current={state.step === i ? 'step' : undefined}
                disabled={!reachable}
                data-testid={`step-${s.key}`}
                data-done={st.done ? 'true' : 'false'}
                data-skipped={st.skipped ? 'true' : undefined}
                data-failing={st.failing.length ? 'true' : 'false'}
                aria-label={`${i}. ${s.title}${st.failing.length ? ' (a check fails)' : st.skipped ? ' (optional, skipped)' : st.done ? ' (complete)' : ' (incomplete)'}`}
                title={st.skipped ? `${s.title}: optional, no shots` : st.done ? `${s.title}: complete` : `${s.title}: ${st.missing[0] ?? ''}`}
                onClick={() => go(state.sessionId, i as StepIndex, state.readOnly)}
              >
                <span className="num" aria-hidden="true">{mark}</span>
                <span className="label">{s.short}</span>
              </button>
            </li>
          );
        })}
      </ol>
    </nav>
  );
}

function StepNav() {
  const { state, detail } = useWizard();
  const st = trueStepStatus(state, state.step, detail);
  const prev = state.step > 0 ? ((state.step - 1) as StepIndex) : null;
  const next = state.step < 5 ? ((state.step + 1) as StepIndex) : null;
  return (
    <div className="stepnav" data-testid="stepnav">
      <button type="button" className="btn" disabled={prev === null || !state.sessionId} data-testid="nav-back" onClick={() => prev !== null && go(state.sessionId, prev, state.readOnly)}>
        ← Back
      </button>
      <span className="status" data-testid="step-status">
        {st.skipped ? `${STEPS[state.step].title}: optional (no shots)` : st.done ? `${STEPS[state.step].title}: complete` : `Still needed: ${st.missing.slice(0, 2).join('; ')}${st.missing.length > 2 ? ` (+${st.missing.length - 2})` : ''}`}
      </span>
      {next !== null && (
        <button type="button" className="btn primary" disabled={!state.sessionId} data-testid="nav-next" onClick={() => go(state.sessionId, next, state.readOnly)}>
          {STEPS[next].short} →
        </button>
      )}
    </div>
  );
}

function Wizard() {
  const { state, loading, loadError, refresh, localEdits, discardEdits, detail } = useWizard();
  const perms = usePermissions();
  // The service answers again after a lost connection: show what it holds now.
  const up = useReachable();
  const wasUp = useRef(up);
  useEffect(() => {
    if (up && !wasUp.current) void refresh();
    wasUp.current = up;
  }, [up, refresh]);
  // A step change shows the new step from its top (not at the old step's scroll position).
  useEffect(() => {
    window.scrollTo(0, 0);
  }, [state.step]);
  // A session the service does not know: no stepper (it would show steps of nothing).
  if (loadError && !loading && state.sessionId && !detail) {
    return (
      <>
        <Msg kind="error" testid="load-error">{loadError}</Msg>
        <p><a className="btn" href="#/" data-testid="back-to-list">Back to the calibrations</a></p>
      </>
    );
  }
  return (
    <>
      <Stepper />
      {!perms.edit && (
        <Msg kind="info" testid="role-banner">
          Signed in as {perms.role}: the inputs are shown read-only ({ROLE_REASON}).{perms.signOff && state.sessionId && state.step !== 5 ? <> <a href={`#/s/${state.sessionId}/5${state.readOnly ? '?view=1' : ''}`}>Review and sign off the result</a></> : null}
        </Msg>
      )}
      {perms.edit && state.readOnly && state.sessionId && (
        <Msg kind="info" testid="readonly-banner">
          Read-only review of session {state.sessionId}. {state.step !== 5 && <a href={`#/s/${state.sessionId}/5?view=1`}>See the result</a>}
        </Msg>
      )}
      {loadError && <Msg kind="error" testid="load-error">{loadError}</Msg>}
      {loading && <p className="muted" data-testid="loading">Loading the session…</p>}
      {localEdits.length > 0 && (
        <Msg kind="warn" testid="draft-notice">
          This page shows your edits on this tablet, not yet stored: {localEdits.join('; ')}.{' '}
          <button type="button" className="btn small" data-testid="discard-edits" onClick={discardEdits}>Discard my edits</button>
        </Msg>
      )}
      {state.notice && <Msg kind={state.notice.kind === 'error' ? 'error' : 'info'} testid="notice">{state.notice.text}</Msg>}
      <div data-testid={`screen-${STEPS[state.step].key}`}>
        <h1>{state.step}. {STEPS[state.step].title}</h1>
        {state.step === 0 && <SetupStep />}
        {state.step === 1 && <ChainStep />}
        {state.step === 2 && <NestsStep />}
        {state.step === 3 && <CaptureStep />}
        {state.step === 4 && <EvaluationStep />}
        {state.step === 5 && <ResultStep />}
      </div>
      <StepNav />
    </>
  );
}

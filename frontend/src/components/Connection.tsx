/** Lost connection: while the service does not answer, a banner says so and names the files
 * that were not stored (each screen offers Retry beside its file); the service's health is asked
 * every POLL_MS, and the banner goes as soon as the service answers again. */
import { useEffect, useSyncExternalStore } from 'react';
import { onConnectionChange, request, serviceReachable } from '../api/client';
import { Msg } from './ui';

const POLL_MS = 1500;

/** Files whose upload got no answer from the service (until stored or retried). */
let lost: readonly string[] = [];
const listeners = new Set<() => void>();
const emit = () => listeners.forEach((f) => f());
export function markLost(file: string): void {
  if (!lost.includes(file)) lost = [...lost, file];
  emit();
}
export function clearLost(file: string): void {
  if (lost.includes(file)) lost = lost.filter((f) => f !== file);
  emit();
}
const subscribeLost = (f: () => void) => {
  listeners.add(f);
  return () => { listeners.delete(f); };
};
export function useLostFiles(): readonly string[] {
  return useSyncExternalStore(subscribeLost, () => lost);
}

export function useReachable(): boolean {
  return useSyncExternalStore((f) => onConnectionChange(f), serviceReachable);
}

export function ConnectionBanner(props: { onBack?: () => void }) {
  const up = useReachable();
  const files = useLostFiles();
  const { onBack } = props;
  useEffect(() => {
    if (up) return;
    const t = window.setInterval(() => { void request('/api/health').catch(() => undefined); }, POLL_MS);
    return () => window.clearInterval(t);
  }, [up]);
  useEffect(() => {
    if (up) onBack?.();
  }, [up, onBack]);
  if (up) return null;
  return (
    <Msg kind="error" testid="connection-lost">
      The service cannot be reached: check the tablet's network.{files.length > 0 ? ` Not stored: ${files.join(', ')} (Retry beside each once the service answers).` : ''} Your entries are kept on this tablet; this message goes when the service answers again.
    </Msg>
  );
}

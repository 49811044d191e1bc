import { useState } from 'react';
import { messageOf } from '../api/client';

/**
 * Busy flag and error message of a card's service actions. `act(fn)` makes a handler that clears
 * the error, is busy while `fn` runs, and shows the message of whatever `fn` throws (an
 * `ApiError` carries the service's own message).
 */
export function useAction(initialError: string | null = null) {
  const [busy, setBusy] = useState(false);
  const [error, setError] = useState<string | null>(initialError);
  const act = (fn: () => Promise<void>) => async () => {
    setError(null);
    setBusy(true);
    try {
      await fn();
    } catch (e) {
      setError(messageOf(e));
    } finally {
      setBusy(false);
    }
  };
  return { busy, error, setError, act };
}

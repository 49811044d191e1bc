// The wizard's first page of the sessions list, timed in Debian's Chromium at 1024x768 (used by
// bench/history.py): from the tap on Calibrations (on the studies page) until the page's 50 rows
// are drawn. Prints {"median_s", "times_s"} of 5 taps after one warm-up.
//   node bench/history_wizard.mjs http://127.0.0.1:PORT
import { launchBrowser } from '../frontend/e2e/harness.mjs';

const base = process.argv[2];
const br = await launchBrowser();
try {
  const page = await (await br.browser.newContext({ viewport: { width: 1024, height: 768 } })).newPage();
  const times = [];
  for (let k = 0; k < 6; k++) {
    await page.goto(`${base}/#/studies`);
    await page.getByTestId('nav-studies').waitFor();
    const t0 = Date.now();
    await page.getByTestId('nav-home').click();
    await page.waitForFunction(() => document.querySelectorAll('[data-testid^=session-row-]').length >= 50);
    if (k > 0) times.push((Date.now() - t0) / 1000);
  }
  times.sort((a, b) => a - b);
  console.log(JSON.stringify({ median_s: times[Math.floor(times.length / 2)], times_s: times }));
} finally {
  await br.close();
}

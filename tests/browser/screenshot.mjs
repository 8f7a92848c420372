// Open a page in headless Chromium (Debian's /usr/bin/chromium, software WebGL), wait
// until the rerun viewer has rendered, and save a screenshot.
//   node screenshot.mjs URL OUT.png [TIMEOUT_S]
// Waits for a <canvas> and then for the page's console to stay quiet for QUIET_MS;
// every wait is bounded by TIMEOUT_S. Exits non-zero on failure.
import { chromium } from 'playwright-core';

// The viewer draws into a <canvas>; a screenshot need not wait for `document.fonts.ready`,
// which headless Chromium sometimes never resolves (seen in CI: "waiting for fonts to
// load..." until the 30 s screenshot timeout). Playwright skips that wait with this set.
process.env.PW_TEST_SCREENSHOT_NO_FONTS_READY = '1';

const [url, out, timeoutArg] = process.argv.slice(2);
const timeout = 1000 * Number(timeoutArg ?? 150);
const QUIET_MS = 8000;
const deadline = Date.now() + timeout;

const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM ?? '/usr/bin/chromium',
  args: [
    '--no-sandbox', '--disable-quic', '--no-first-run', '--disable-background-networking',
    '--disable-component-update', '--disable-sync', '--enable-unsafe-swiftshader',
    '--use-angle=swiftshader', '--ignore-gpu-blocklist',
  ],
});
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 850 } });
  // Loopback only: the viewer asks for a few resources elsewhere (fonts, links); they
  // are refused here, before any lookup or connection.
  let refused = 0;
  await page.route('**/*', (route) => {
    const { protocol, hostname } = new URL(route.request().url());
    const local = ['127.0.0.1', 'localhost', '[::1]'].includes(hostname);
    if (local || protocol === 'data:' || protocol === 'blob:') return route.continue();
    refused += 1;
    return route.abort();
  });
  let last = Date.now();
  let lines = 0;
  page.on('console', () => { last = Date.now(); lines += 1; });
  await page.goto(url, { timeout });
  await page.waitForSelector('canvas', { timeout: Math.max(1000, deadline - Date.now()) });
  // The viewer's Wasm is large: wait for it to start talking, then to settle.
  while (Date.now() < deadline && (lines === 0 || Date.now() - last < QUIET_MS)) {
    await page.waitForTimeout(500);
  }
  if (Date.now() >= deadline) throw new Error(`viewer did not settle within ${timeout / 1000} s`);
  await page.screenshot({ path: out });
  console.log(`screenshot ${out} after ${lines} console lines (${refused} requests off loopback refused)`);
} finally {
  await browser.close();
}

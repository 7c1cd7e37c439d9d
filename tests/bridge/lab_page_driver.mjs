// node lab_page_driver.mjs PROFILE_DIR
// Drives the browser lab page in headless Chromium (Debian's /usr/bin/chromium via playwright-core) for a
// Python test: one JSON command per stdin line, one JSON answer per stdout line ({"ok": ..., "value"|"error"}).
// Commands: {"op":"goto","url"}, {"op":"eval","js"} (an expression, awaited), {"op":"wait","js","timeout_s"}
// (until the expression is truthy), {"op":"click","testid"}, {"op":"select","testid","value"},
// {"op":"press"|"keydown"|"keyup","key"}, {"op":"requests"} (every URL the page requested), {"op":"console"},
// {"op":"screenshot","path"}, {"op":"quit"}. Environment: CHROMIUM (the browser), LAB_PAGE_COMPOSITING (gpu: keep
// Chromium's compositing in the GPU process, SwiftShader here; otherwise on the CPU).
import { chromium } from 'playwright-core';
import readline from 'node:readline';

const [userDataDir] = process.argv.slice(2);
const browser = await chromium.launchPersistentContext(userDataDir, {
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  headless: true,
  viewport: { width: 1400, height: 800 },
  args: ['--no-sandbox', '--disable-quic', '--no-first-run', '--disable-background-networking',
         '--disable-component-update', '--disable-sync', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
         // The page's compositing on the CPU: SwiftShader (software GL) compositing kept the GPU process's main
         // thread busy a whole core and the page at 2 frames/s (bench/bench_browser_lab.py compares both);
         // WebGL still draws through SwiftShader. LAB_PAGE_COMPOSITING=gpu keeps Chromium's default.
         ...(process.env.LAB_PAGE_COMPOSITING === 'gpu' ? [] : ['--disable-gpu-compositing'])],
});
const page = browser.pages()[0] || await browser.newPage();
const requests = [];
const logs = [];
// Every request the page makes goes through here: recorded, and let through only to this machine.
await page.route('**/*', (route) => {
  const url = route.request().url();
  requests.push(url);
  const host = new URL(url).hostname;
  if (host === '127.0.0.1' || host === 'localhost' || url.startsWith('data:') || url.startsWith('blob:')) route.continue();
  else route.abort();
});
page.on('websocket', (ws) => requests.push(ws.url()));
page.on('console', (m) => logs.push(m.type() + ': ' + m.text()));
page.on('pageerror', (e) => logs.push('pageerror: ' + e.message));

const sel = (testid) => `[data-testid="${testid}"]`;
async function run(c) {
  switch (c.op) {
    case 'goto': await page.goto(c.url); return null;
    case 'eval': return await page.evaluate(`(async () => (${c.js}))()`);
    case 'wait':
      await page.waitForFunction(c.js, null, { timeout: (c.timeout_s || 30) * 1000, polling: 100 });
      return await page.evaluate(`(async () => (${c.js}))()`);
    case 'click': await page.click(sel(c.testid)); return null;
    case 'select': await page.selectOption(sel(c.testid), c.value); return null;
    case 'press': await page.keyboard.press(c.key); return null;
    case 'keydown': await page.keyboard.down(c.key); return null;
    case 'keyup': await page.keyboard.up(c.key); return null;
    case 'requests': return requests.slice();
    case 'console': return logs.slice(-50);
    case 'screenshot': await page.screenshot({ path: c.path }); return null;
    default: throw new Error('unknown op ' + c.op);
  }
}

const rl = readline.createInterface({ input: process.stdin });
for await (const line of rl) {
  if (!line.trim()) continue;
  const c = JSON.parse(line);
  if (c.op === 'quit') break;
  try {
    console.log(JSON.stringify({ ok: true, value: await run(c) }));
  } catch (e) {
    console.log(JSON.stringify({ ok: false, error: String(e && e.message || e), console: logs.slice(-30) }));
  }
}
await browser.close();
process.exit(0);

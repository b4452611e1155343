// Opens the Rerun web viewer (served by `rerun --web-viewer`) in headless Chromium and saves a
// screenshot once the wasm viewer has drawn the recording. Usage: node shot.mjs OUT.png [wait_s]
import { chromium } from 'playwright-core';

const out = process.argv[2] ?? 'viewer.png';
const waitSeconds = Number(process.argv[3] ?? 40);
const url = 'http://127.0.0.1:9091?url=' + encodeURIComponent('rerun+http://127.0.0.1:9876/proxy');
const browser = await chromium.launch({
  executablePath: '/usr/bin/chromium',
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--disable-background-networking',
    '--disable-component-update', '--disable-sync', '--no-first-run'],
});
const page = await browser.newPage({ viewport: { width: 1600, height: 1000 } });
await page.goto(url);
await page.waitForTimeout(waitSeconds * 1000);
await page.screenshot({ path: out });
await browser.close();
console.log(`wrote ${out}`);

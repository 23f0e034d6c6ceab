// End-to-end test of the rig viewer: `superpose view` on the ict-demo ground-truth rig, driven in
// headless Debian chromium by Playwright (playwright-core from apps/viewer/node_modules).
//
//   node tests/apps/test_viewer.mjs SUPERPOSE_BINARY VIEW_FIXTURE WORK_DIR
//
// The first-render time is measured on SUPERPOSE_VIEWER_TIMING_RIG (a rig folder, e.g. a fit of
// ict-dev) when set, else on the fixture rig (the same size: 8060 vertices, 36 targets): five
// loads, each the first page of a fresh browser, printed, not asserted.
//
// Exit 0 pass, 1 fail, 77 skipped (no /usr/bin/chromium; the reason is printed).
import { spawn, spawnSync } from 'node:child_process';
import { cpSync, existsSync, mkdirSync, readFileSync, rmSync, statSync, writeFileSync } from 'node:fs';
import net from 'node:net';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const repo = join(here, '..', '..');
const [superpose, fixture, work] = process.argv.slice(2);
const chromiumPath = '/usr/bin/chromium';
const t0 = Date.now();
let failures = 0;

function check(ok, what) {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (!ok) failures++;
}
function fatal(msg) {
  console.error(`FAIL ${msg}`);
  process.exit(1);
}

if (!superpose || !fixture || !work) fatal('usage: test_viewer.mjs SUPERPOSE_BINARY VIEW_FIXTURE WORK_DIR');
if (!existsSync(chromiumPath)) {
  console.log(`SKIP: ${chromiumPath} not installed (Debian package chromium, scripts/packages.txt; run scripts/setup.sh)`);
  process.exit(77);
}
const pwPath = join(repo, 'apps/viewer/node_modules/playwright-core/index.mjs');
if (!existsSync(pwPath)) fatal(`${pwPath} missing: run scripts/setup.sh (npm ci in apps/viewer)`);
const { chromium } = await import(pwPath);

rmSync(work, { recursive: true, force: true });
mkdirSync(work, { recursive: true });
const session = join(repo, 'datasets/ict-demo/session.json');

// 1. The fixture rig and superpose's own values.
const fx = spawnSync(fixture, [work], { encoding: 'utf8' });
if (fx.status !== 0) fatal(`view_fixture exited ${fx.status}: ${fx.stderr}`);
const expected = JSON.parse(readFileSync(join(work, 'expected.json'), 'utf8'));
const rigDir = join(work, 'rig');

// 2. --out writes a self-contained folder.
const outDir = join(work, 'out');
const w = spawnSync(superpose, ['view', rigDir, '--session', session, '--out', outDir, '-q'], { encoding: 'utf8' });
check(w.status === 0, `view --out exits 0 (${w.status} ${w.stderr.trim()})`);
for (const f of ['index.html', 'viewer.js', 'viewer.css', 'rig.glb', 'rig.json', 'viewer.json'])
  check(existsSync(join(outDir, f)) && statSync(join(outDir, f)).size > 0, `--out folder has ${f}`);
const manifest = JSON.parse(readFileSync(join(outDir, 'viewer.json'), 'utf8'));
{
  // The viewer's .glb: the neutral's normals, no normal deltas on the targets (the page computes them).
  const b = readFileSync(join(outDir, 'rig.glb'));
  const doc = JSON.parse(b.subarray(20, 20 + b.readUInt32LE(12)).toString('utf8'));
  const prim = doc.meshes[0].primitives[0];
  check(prim.attributes.NORMAL !== undefined && prim.targets.length === 36 && prim.targets.every((t) => t.POSITION !== undefined && t.NORMAL === undefined),
    `rig.glb of the viewer: neutral NORMAL, 36 targets with POSITION deltas only (${b.length} bytes)`);
}
const cap = manifest.captures.find((c) => c.name === expected.capture);
check(manifest.captures.length === 36, `viewer.json: 36 capture presets (${manifest.captures.length})`);
check(cap && cap.scan && cap.residual && existsSync(join(outDir, cap.scan)), `capture ${expected.capture} has scan + residual`);
// A capture with neither aligned/ nor residuals/ in the rig folder: the session's scan posed by the
// rig's alignment.json, and its residual the validation's rig->scan distances (unposed, the scan is
// centimetres away): the same figures `superpose validate` reports for it.
const posed = manifest.captures.find((c) => c.name === expected.posed_capture);
check(posed && posed.scan && posed.residual, `capture ${expected.posed_capture}: scan posed by alignment.json + residual (no fit --write-aligned)`);
const vrep = spawnSync(superpose, ['validate', session, rigDir, '-o', join(work, 'report'), '-q'], { encoding: 'utf8' });
check(vrep.status === 0, `validate of the fixture rig exits 0 (${vrep.status} ${vrep.stderr.trim().slice(-200)})`);
const report = vrep.status === 0 ? JSON.parse(readFileSync(join(work, 'report', 'report.json'), 'utf8')) : { captures: [] };
let posedResidual = null;
if (posed && posed.scan && posed.residual) {
  const ply = readFileSync(join(outDir, posed.scan));
  const header = ply.subarray(0, ply.indexOf('end_header')).toString('latin1');
  const nv = Number((header.match(/element vertex (\d+)/) || [])[1]);
  check(nv === expected.posed_vertices, `posed scan has the session scan's ${expected.posed_vertices} vertices (${nv})`);
  const r = JSON.parse(readFileSync(join(outDir, posed.residual), 'utf8'));
  posedResidual = r;
  const valid = r.distances_mm.filter((d) => d >= 0).sort((a, b) => a - b);
  const median = valid[Math.floor(valid.length / 2)];
  const rc = report.captures.find((c) => c.name === expected.posed_capture);
  const rms = Math.sqrt(valid.reduce((t, d) => t + d * d, 0) / valid.length);
  check(r.distances_mm.length === 8060 && valid.length > 1000 && median < 0.5,
    `rig to posed scan: median ${median.toFixed(3)} mm over ${valid.length} vertices (the face region; -1 elsewhere)`);
  check(rc && valid.length === rc.rig_to_scan.count && Math.abs(rms - rc.rig_to_scan.rms_mm) < 1e-9 &&
    Math.abs(r.max_mm - rc.rig_to_scan.p95_mm) < 1e-12,
    `the heatmap's distances are the validation's: ${valid.length} vertices, rms ${rms.toFixed(4)} mm, colour scale to p95 ` +
    `${r.max_mm.toFixed(4)} mm (report.json: ${rc ? `${rc.rig_to_scan.count}, ${rc.rig_to_scan.rms_mm.toFixed(4)}, ${rc.rig_to_scan.p95_mm.toFixed(4)}` : 'missing'})`);
}
// Without alignment.json there are no poses: a capture with an aligned mesh (and no residual file)
// gets the residual computed by view from that mesh (the rig evaluated there lies on it: ~0); the
// posed capture has no scan.
{
  const noAlign = join(work, 'rig-no-alignment');
  cpSync(rigDir, noAlign, { recursive: true, filter: (f) => !f.endsWith('alignment.json') });
  const out2 = join(work, 'out-no-alignment');
  const w2 = spawnSync(superpose, ['view', noAlign, '--session', session, '--out', out2, '-q'], { encoding: 'utf8' });
  check(w2.status === 0, `view --out of a rig folder without alignment.json exits 0 (${w2.status})`);
  const m2 = w2.status === 0 ? JSON.parse(readFileSync(join(out2, 'viewer.json'), 'utf8')) : { captures: [] };
  const computed = m2.captures.find((c) => c.name === expected.mesh_capture && c.scan && c.residual);
  if (computed) {
    const r = JSON.parse(readFileSync(join(out2, computed.residual), 'utf8'));
    const valid = r.distances_mm.filter((d) => d >= 0);
    check(r.distances_mm.length === 8060 && valid.length > 7000 && Math.max(...valid) < 1e-6,
      `view computed ${computed.name}'s residual from its aligned mesh (${valid.length} of ${r.distances_mm.length} vertices, ` +
      `max ${Math.max(...valid).toExponential(1)} mm: the rig lies on that scan)`);
  } else {
    check(false, 'without alignment.json: a capture with an aligned mesh and a residual computed by view');
  }
  const p2 = m2.captures.find((c) => c.name === expected.posed_capture);
  check(p2 && !p2.scan && !p2.residual, `without alignment.json ${expected.posed_capture} has no scan and no residual`);
}
check(!readFileSync(join(outDir, 'viewer.js'), 'utf8').match(/https?:\/\/(cdn|unpkg|esm\.sh)/), 'viewer.js loads nothing from a CDN');
const bad = spawnSync(superpose, ['view', join(work, 'no-such-rig'), '--out', join(work, 'x')], { encoding: 'utf8' });
check(bad.status === 4 || bad.status === 3, `view of a missing rig folder exits 3/4 (${bad.status})`);
const badPort = spawnSync(superpose, ['view', rigDir, '--port', '70000'], { encoding: 'utf8' });
check(badPort.status === 2, `--port 70000 exits 2 (${badPort.status})`);

// 3. Serve it.
function startServer(dir, extra = []) {
  const proc = spawn(superpose, ['view', dir, ...extra, '--port', '0', '-q'], { stdio: ['ignore', 'pipe', 'pipe'] });
  let err = '';
  proc.stderr.on('data', (d) => (err += d));
  const port = new Promise((resolve, reject) => {
    let out = '';
    const timer = setTimeout(() => reject(new Error(`no "serving" line in 30 s; stderr: ${err}`)), 30000);
    proc.stdout.on('data', (d) => {
      out += d;
      const m = out.match(/serving http:\/\/127\.0\.0\.1:(\d+)\//);
      if (m) {
        clearTimeout(timer);
        resolve(Number(m[1]));
      }
    });
    proc.on('exit', (code) => reject(new Error(`view exited ${code}: ${err}`)));
  });
  return { proc, port };
}
function stopServer(proc) {
  proc.kill('SIGINT');
  return new Promise((r) => {
    const t = setTimeout(() => r('timeout'), 5000);
    proc.on('exit', (c) => { clearTimeout(t); r(c); });
  });
}
const srv = startServer(rigDir, ['--session', session]);
const server = srv.proc;
const port = await srv.port.catch((e) => fatal(e.message));
const base = `http://127.0.0.1:${port}/`;
console.log(`server on ${base} after ${Date.now() - t0} ms`);

function raw(request) {
  return new Promise((resolve) => {
    const s = net.connect(port, '127.0.0.1', () => s.write(request));
    let data = '';
    s.on('data', (d) => (data += d.toString('latin1')));
    s.on('end', () => resolve(data));
    s.on('error', () => resolve(data));
  });
}
const status = (resp) => Number((resp.match(/^HTTP\/1\.1 (\d+)/) || [])[1]);
const r1 = await fetch(base);
const html = await r1.text();
check(r1.status === 200 && r1.headers.get('content-type').startsWith('text/html') && html.includes('viewer.js'), 'GET / is index.html, text/html');
const r2 = await fetch(base + 'rig.glb');
const glb = new Uint8Array(await r2.arrayBuffer());
check(glb.length === statSync(join(outDir, 'rig.glb')).size && glb[0] === 0x67, `rig.glb served whole (${glb.length} bytes)`);
check(r2.status === 200 && r2.headers.get('content-type') === 'model/gltf-binary', 'rig.glb is model/gltf-binary');
const r3 = await fetch(base + 'viewer.js');
await r3.arrayBuffer();
check(r3.headers.get('content-type').startsWith('text/javascript'), 'viewer.js is text/javascript');
check(status(await raw('GET /../../etc/passwd HTTP/1.1\r\nHost: x\r\n\r\n')) === 403, 'GET /../../etc/passwd is 403');
check(status(await raw('GET /%2e%2e/%2e%2e/etc/passwd HTTP/1.1\r\nHost: x\r\n\r\n')) === 403, 'GET /%2e%2e/... is 403');
check(status(await raw('GET /nothing.json HTTP/1.1\r\nHost: x\r\n\r\n')) === 404, 'a missing file is 404');
check(status(await raw('POST / HTTP/1.1\r\nHost: x\r\nContent-Length: 0\r\n\r\n')) === 405, 'POST is 405');
check(status(await raw('garbage\r\n\r\n')) === 400, 'a malformed request line is 400');

// 4. The first render, each time the first page of a fresh browser (the GPU process keeps compiled
// shaders for later pages). The browser is left 1.5 s on about:blank first: a fresh chromium spends
// its first half second loading its own pages (the omnibox popup's WebUI), work that is not the
// viewer's and that a browser the user already has open has done. The test waits for the page's
// console line instead of polling it (waitForFunction injects a script and runs a callback every
// frame while the page loads).
const browserArgs = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
  '--disable-component-update', '--disable-sync', '--use-angle=swiftshader', '--enable-unsafe-swiftshader'];
{
  const timingRig = process.env.SUPERPOSE_VIEWER_TIMING_RIG || rigDir;
  const tsrv = startServer(timingRig);
  const tport = await tsrv.port.catch((e) => fatal(e.message));
  const runs = [];
  const loadavg = () => readFileSync('/proc/loadavg', 'utf8').split(' ')[0];
  for (let k = 0; k < 5; ++k) {
    const ctx = await chromium.launchPersistentContext(join(work, `timing-profile-${k}`), {
      executablePath: chromiumPath, viewport: { width: 1400, height: 900 }, args: browserArgs });
    try {
      const pg = ctx.pages()[0] || await ctx.newPage();
      await pg.goto('about:blank');
      await new Promise((r) => setTimeout(r, 1500));
      const load = loadavg();
      const done = pg.waitForEvent('console', { predicate: (m) => m.text().startsWith('superpose viewer:'), timeout: 60000 });
      await pg.goto(`http://127.0.0.1:${tport}/`, { waitUntil: 'commit' });
      await done;
      const r = await pg.evaluate(() => ({ error: window.superposeViewer.error, t: window.superposeViewer.timings,
        n: window.superposeViewer.vertexCount(), targets: window.superposeViewer.targetCount(),
        renderer: window.superposeViewer.renderer(), aa: window.superposeViewer.antialias() }));
      if (r.error) throw new Error(r.error);
      runs.push(r);
      let prev = 0;
      const parts = Object.entries(r.t).sort((a, b) => a[1] - b[1]).map(([name, ms]) => { const d = ms - prev; prev = ms; return `${name} +${d.toFixed(0)}`; });
      console.log(`first render ${r.t.drawn.toFixed(0)} ms after navigation start (load ${k + 1}, load average ${load}: ${parts.join(', ')})`);
    } catch (e) {
      check(false, `timing load ${k + 1}: ${e.message}`);
    } finally {
      await ctx.close();
    }
  }
  if (runs.length) {
    const ms = runs.map((r) => r.t.drawn).sort((a, b) => a - b);
    console.log(`first render: median ${ms[Math.floor(ms.length / 2)].toFixed(0)} ms of ${ms.map((x) => x.toFixed(0)).join(', ')} ` +
      `(${timingRig}: ${runs[0].n} vertices, ${runs[0].targets} morph targets; headless chromium, ${runs[0].renderer}, ` +
      `${runs[0].aa ? '' : 'no '}multisampling; goal < 2000 ms, not asserted)`);
  }
  check((await stopServer(tsrv.proc)) === 0, 'timing server stops on SIGINT');
}

// 5. The page in chromium.
// A fresh profile (Playwright takes it as launchPersistentContext's userDataDir, which it passes
// to chromium as --user-data-dir).
const context = await chromium.launchPersistentContext(join(work, 'chromium-profile'), {
  executablePath: chromiumPath,
  viewport: { width: 1400, height: 900 },
  acceptDownloads: true,
  args: browserArgs,
});
try {
  const page = await context.newPage();
  const logs = [];
  page.on('console', (m) => logs.push(`${m.type()}: ${m.text()}`));
  page.on('pageerror', (e) => logs.push(`pageerror: ${e.message}`));
  const external = [];
  // (the loader's worker runs from a blob: URL of the page's own origin)
  page.on('request', (r) => { if (!r.url().startsWith(base) && !r.url().startsWith(`blob:${base}`)) external.push(r.url()); });
  await page.goto(base);
  await page.waitForFunction(() => window.superposeViewer && (window.superposeViewer.ready || window.superposeViewer.error), null,
    { timeout: 60000 });
  const err = await page.evaluate(() => window.superposeViewer.error);
  if (err) throw new Error(`page error: ${err}\n${logs.join('\n')}`);
  check((await page.evaluate(() => window.superposeViewer.programs())) === 1, 'one shader program for the first frame (none recompiled)');
  const gpu = await page.evaluate(() => ({ renderer: window.superposeViewer.renderer(), aa: window.superposeViewer.antialias() }));
  check(/swiftshader/i.test(gpu.renderer) && !gpu.aa, `software WebGL (${gpu.renderer}): drawn without multisampling`);
  check(external.length === 0, `no request leaves the server (${external.join(', ')})`);
  const V = (f, ...a) => page.evaluate(f, ...a);
  const shapes = await V(() => window.superposeViewer.shapes());
  check(shapes.length === 20, `20 sliders (${shapes.length})`);
  check((await page.locator('input[type=range]').count()) === 20, '20 range inputs on the page');
  check((await page.locator('.meter').count()) === 16, '16 corrective meters');
  check(await page.locator('legend', { hasText: 'brows' }).count() >= 2, 'sliders grouped by region and side (brows left/right)');

  async function canvasStats() {
    return V(() => new Promise((resolve) => {
      const url = window.superposeViewer.screenshot();
      const img = new Image();
      img.onload = () => {
        const c = document.createElement('canvas');
        c.width = img.width;
        c.height = img.height;
        const g = c.getContext('2d');
        g.drawImage(img, 0, 0);
        const d = g.getImageData(0, 0, c.width, c.height).data;
        const bg = [d[0], d[1], d[2]];
        let fg = 0;
        const colours = new Set();
        for (let i = 0; i < d.length; i += 4) {
          if (Math.abs(d[i] - bg[0]) + Math.abs(d[i + 1] - bg[1]) + Math.abs(d[i + 2] - bg[2]) > 30) fg++;
          if (i % 64 === 0) colours.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
        }
        resolve({ fg: fg / (d.length / 4), colours: colours.size, url });
      };
      img.src = url;
    }));
  }
  async function shot(name) {
    await V(() => window.superposeViewer.renderNow());
    const file = join(work, `${name}.png`);
    await page.locator('#view').screenshot({ path: file });
    const s = await canvasStats();
    const size = statSync(file).size;
    check(s.fg > 0.05 && s.colours > 20 && size > 10000,
      `screenshot ${name}.png not blank (${(100 * s.fg).toFixed(1)}% foreground, ${s.colours} colours, ${size} bytes)`);
    return s;
  }
  const s0 = await shot('neutral');

  // Move the AU01_L slider with the mouse (L/R linked): AU01_R follows, AU01_L+AU01_R = product.
  check((await V(() => window.superposeViewer.maxDisplacement())) === 0, 'neutral: no displacement');
  const box = await page.locator('#slider-AU01_L').boundingBox();
  await page.mouse.move(box.x + 3, box.y + box.height / 2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width * 0.6, box.y + box.height / 2, { steps: 8 });
  await page.mouse.move(box.x + box.width * 0.8, box.y + box.height / 2, { steps: 8 });
  await page.mouse.up();
  const wts = await V(() => window.superposeViewer.weights());
  const acts = await V(() => window.superposeViewer.activations());
  const meters = await V(() => window.superposeViewer.meters());
  const moved = await V(() => window.superposeViewer.maxDisplacement());
  check(wts.AU01_L > 0.5 && wts.AU01_L < 0.95, `mouse drag set AU01_L to ${wts.AU01_L}`);
  check(wts.AU01_R === wts.AU01_L, `link moved AU01_R with it (${wts.AU01_R})`);
  check(moved > 1e-4, `the mesh moved (${(moved * 1000).toFixed(3)} mm at most)`);
  const prod = wts.AU01_L * wts.AU01_R;
  check(Math.abs(acts['AU01_L+AU01_R'] - prod) < 1e-12 && Math.abs(meters['AU01_L+AU01_R'] - prod) < 6e-4,
    `meter AU01_L+AU01_R = ${meters['AU01_L+AU01_R']} = AU01_L * AU01_R = ${prod.toFixed(4)}`);
  const s1 = await shot('slider');
  check(s1.url !== s0.url, 'the slider changed the picture');

  // Unlinked: only the one side moves.
  await page.locator('#link').uncheck();
  const box2 = await page.locator('#slider-AU12_R').boundingBox();
  await page.mouse.click(box2.x + box2.width * 0.5, box2.y + box2.height / 2);
  const w2 = await V(() => window.superposeViewer.weights());
  check(w2.AU12_R > 0.3 && w2.AU12_L === 0, `unlinked: AU12_R ${w2.AU12_R}, AU12_L stays ${w2.AU12_L}`);

  // Keyboard: arrows step the selected slider by 0.05; 0 resets all.
  await page.locator('#slider-AU09').focus();
  await page.keyboard.press('ArrowUp');
  await page.keyboard.press('ArrowUp');
  const w3 = await V(() => window.superposeViewer.weights());
  check(Math.abs(w3.AU09 - 0.1) < 1e-9, `two ArrowUp steps: AU09 = ${w3.AU09}`);
  await page.keyboard.press('0');
  const w4 = await V(() => window.superposeViewer.weights());
  check(Object.values(w4).every((v) => v === 0), 'key 0 resets every slider');
  check((await V(() => window.superposeViewer.maxDisplacement())) === 0, 'after reset the mesh is the neutral');

  // The meters against superpose's own evaluation (ActivationPlan::activations, evaluate).
  let worstA = 0, worstX = 0, worstN = 0;
  for (const c of expected.cases) {
    await V((wc) => window.superposeViewer.setWeights(wc), c.weights);
    const a = await V(() => window.superposeViewer.activations());
    for (const [name, v] of Object.entries(c.activations)) worstA = Math.max(worstA, Math.abs(a[name] - v));
    for (const [i, x] of Object.entries(c.vertices_mm)) {
      const p = await V((k) => window.superposeViewer.rigVertexWorld(k), Number(i));
      for (let d = 0; d < 3; ++d) worstX = Math.max(worstX, Math.abs(p[d] * 1000 - x[d]));
      const nrm = await V((k) => window.superposeViewer.rigVertexNormal(k), Number(i));
      for (let d = 0; d < 3; ++d) worstN = Math.max(worstN, Math.abs(nrm[d] - c.normals[i][d]));
    }
  }
  check(worstA < 1e-12, `corrective activations match superpose's ActivationPlan (worst ${worstA.toExponential(2)})`);
  check(worstX < 1e-3, `evaluated vertices match superpose's evaluate (worst ${worstX.toExponential(2)} mm)`);
  check(worstN < 1e-4, `the page's normals of the evaluated mesh match superpose's vertex_normals (worst ${worstN.toExponential(2)})`);

  // A capture preset, its scan overlay and residual heatmap.
  await page.selectOption('#preset', expected.capture);
  await page.waitForFunction(() => !document.getElementById('overlay').disabled, null, { timeout: 10000 });
  const w5 = await V(() => window.superposeViewer.weights());
  const capW = cap.activations;
  check(Object.entries(w5).every(([k, v]) => v === (capW[k] ?? 0)), `preset ${expected.capture} set the sliders`);
  const sPreset = await shot('preset');
  await page.locator('#overlay').check();
  check(await V(() => window.superposeViewer.overlayVisible()), 'scan overlay visible');
  check((await V(() => window.superposeViewer.overlayPoints())) === 8060, 'overlay has the 8060 scan points');
  const sOverlay = await shot('overlay');
  check(sOverlay.url !== sPreset.url, 'the overlay changed the picture');
  await page.locator('#overlay').uncheck();
  // The session's scan posed by alignment.json, over the rig at that capture.
  await page.selectOption('#preset', expected.posed_capture);
  await page.waitForFunction(() => !document.getElementById('overlay').disabled, null, { timeout: 10000 });
  await page.locator('#overlay').check();
  await page.waitForFunction((n) => window.superposeViewer.overlayPoints() === n, expected.posed_vertices, { timeout: 10000 });
  const near = await V(() => window.superposeViewer.overlayNearestMm(200));
  check(near < 3, `posed scan overlay lies on the rig (median nearest scan vertex ${near.toFixed(2)} mm over 200 rig vertices: ` +
    'the scan\'s vertex spacing; unposed it is about 100 mm away)');
  const sPosed = await shot('posed-overlay');
  check(sPosed.url !== sPreset.url, 'the posed overlay changed the picture');
  await page.locator('#overlay').uncheck();
  await page.locator('#heatmap').check();
  const bar = await page.locator('#colourbar-max').textContent();
  check(posedResidual && bar === `${posedResidual.max_mm.toFixed(2)} mm`, `${expected.posed_capture}'s heatmap: colour bar to the validation's p95 (${bar})`);
  await shot('posed-heatmap');
  await page.locator('#heatmap').uncheck();
  await page.selectOption('#preset', expected.capture);
  await page.waitForFunction(() => !document.getElementById('heatmap').disabled, null, { timeout: 10000 });
  await page.locator('#heatmap').check();
  check(await V(() => window.superposeViewer.heatmapOn()), 'residual heatmap on');
  check(await page.locator('#colourbar').isVisible(), 'heatmap colour bar shown');
  const sHeat = await shot('heatmap');
  check(sHeat.colours > sPreset.colours, `the heatmap adds colours (${sPreset.colours} -> ${sHeat.colours})`);
  await page.locator('#flat').check();
  const sFlat = await shot('flat');
  check(sFlat.url !== sHeat.url, 'flat shading changed the picture');

  // Screenshot button downloads a PNG.
  const [download] = await Promise.all([page.waitForEvent('download'), page.locator('#screenshot').click()]);
  const pngFile = join(work, 'download.png');
  await download.saveAs(pngFile);
  const png = readFileSync(pngFile);
  check(png.length > 10000 && png.readUInt32BE(0) === 0x89504e47, `screenshot button saved a PNG (${png.length} bytes)`);
  await page.locator('#reset-view').click();

  // The other rules: the same weights through the page and through ActivationPlan.
  for (const [rule, exp] of Object.entries(expected.rules)) {
    const other = startServer(exp.rig);
    const p2 = await other.port;
    const page2 = await context.newPage();
    await page2.goto(`http://127.0.0.1:${p2}/`);
    await page2.waitForFunction(() => window.superposeViewer && (window.superposeViewer.ready || window.superposeViewer.error),
      null, { timeout: 60000 });
    const e2 = await page2.evaluate(() => window.superposeViewer.error);
    check(!e2, `${rule} rig loads (${e2 || 'no error'})`);
    let worst = 0, spread = 0;
    for (const [i, c] of exp.cases.entries()) {
      await page2.evaluate((wc) => window.superposeViewer.setWeights(wc), c.weights);
      const a = await page2.evaluate(() => window.superposeViewer.activations());
      for (const [name, v] of Object.entries(c.activations)) {
        worst = Math.max(worst, Math.abs(a[name] - v));
        spread = Math.max(spread, Math.abs(v - expected.cases[i].activations[name]));  // vs the product rule
      }
    }
    check(worst < 1e-12, `${rule} rule: meters match ActivationPlan (worst ${worst.toExponential(2)}, ` +
      `up to ${spread.toFixed(3)} from the product rule)`);
    if (rule === 'min') check(spread > 0.01, 'min differs from product');
    if (rule === 'hierarchical') {
      const reads = await page2.evaluate(() =>
        window.superposeViewer.correctives().filter((c) => c.driver.inputs.some((x) => x.corrective !== undefined)).length);
      check(reads > 0, `hierarchical: ${reads} drivers read another corrective`);
    }
    await page2.close();
    check((await stopServer(other.proc)) === 0, `${rule} server stops on SIGINT`);
  }
  if (failures) console.log(logs.join('\n'));
} catch (e) {
  check(false, `browser part: ${e.message}`);
} finally {
  await context.close();
}

// 6. Ctrl-C stops the server with exit 0.
const code = await stopServer(server);
check(code === 0, `SIGINT stops view with exit 0 (${code})`);
writeFileSync(join(work, 'result.txt'), failures ? `${failures} failures\n` : 'pass\n');
console.log(`${failures ? 'FAILED' : 'passed'}: ${failures} failures in ${((Date.now() - t0) / 1000).toFixed(1)} s`);
process.exit(failures ? 1 : 0);

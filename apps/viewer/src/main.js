// The superpose rig viewer: one slider per muscle action, the correctives as read-only meters driven
// by the rig's rule (rule.js), capture presets, the aligned scan as an overlay and the residual
// heatmap when the folder has them. Loads viewer.json (written by `superpose view`) or, without it,
// rig.glb + rig.json; URL parameters ?glb=, ?rig=, ?manifest= override the names.
import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { PLYLoader } from 'three/examples/jsm/loaders/PLYLoader.js';
import { correctiveActivations, glbJson } from './rule.js';

const params = new URLSearchParams(location.search);
const $ = (id) => document.getElementById(id);
const state = {
  superpose: null, mesh: null, shapes: [], weights: {}, activations: {}, selected: null, linked: true,
  captures: [], capture: null, overlay: null, overlayOn: false, heatOn: false, residual: null,
  firstRenderMs: null, rigJson: null, base: null,
};
const api = { ready: false, error: null };
window.superposeViewer = api;

function status(text, isError = false) {
  const el = $('status');
  el.textContent = text;
  el.className = isError ? 'error' : '';
}

async function fetchOk(url, kind) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status} (${kind})`);
  return r;
}
async function fetchOptionalJson(url) {
  try {
    const r = await fetch(url);
    return r.ok ? await r.json() : null;
  } catch {
    return null;
  }
}

// --- scene --------------------------------------------------------------------------------------
const renderer = new THREE.WebGLRenderer({ canvas: $('view'), antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x2a2d33);
const camera = new THREE.PerspectiveCamera(30, 1, 0.001, 100);
const controls = new OrbitControls(camera, renderer.domElement);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 1.6));
const key = new THREE.DirectionalLight(0xffffff, 1.8);
scene.add(key);
scene.add(key.target);
const material = new THREE.MeshStandardMaterial({ color: 0xd9b8a0, roughness: 0.7, metalness: 0, flatShading: false });
let home = null;
let pending = false;

function resize() {
  const el = renderer.domElement;
  const w = el.clientWidth, h = el.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  requestRender();
}
function requestRender() {
  if (pending) return;
  pending = true;
  requestAnimationFrame(() => {
    pending = false;
    key.position.copy(camera.position);
    key.target.position.copy(controls.target);
    renderer.render(scene, camera);
    if (state.mesh && state.firstRenderMs === null) {
      state.firstRenderMs = performance.now();
      api.firstRenderMs = state.firstRenderMs;
    }
  });
}
controls.addEventListener('change', requestRender);
window.addEventListener('resize', resize);

// The rig keeps the scan's frame, so the view is found from the rig itself: the face looks along
// its mean normal, and up runs from the mouth and chin actions' region to the brows'.
function faceAxes() {
  const g = state.mesh.geometry;
  const pos = g.attributes.position, nrm = g.attributes.normal;
  const front = new THREE.Vector3();
  if (nrm) for (let i = 0; i < nrm.count; ++i) front.add(new THREE.Vector3().fromBufferAttribute(nrm, i));
  if (front.lengthSq() === 0) front.set(0, 0, 1);
  front.normalize();
  const centroid = (regions) => {
    const c = new THREE.Vector3(), p = new THREE.Vector3(), d = new THREE.Vector3();
    let total = 0;
    for (const s of state.superpose.shapes) {
      if (!regions.includes(s.region)) continue;
      const m = g.morphAttributes.position?.[s.target];
      if (!m) continue;
      for (let i = 0; i < m.count; ++i) {
        const w = d.fromBufferAttribute(m, i).length();
        if (w > 0) {
          c.addScaledVector(p.fromBufferAttribute(pos, i), w);
          total += w;
        }
      }
    }
    return total > 0 ? c.divideScalar(total) : null;
  };
  const top = centroid(['brows', 'eyes', 'forehead']), bottom = centroid(['mouth', 'chin', 'jaw', 'lips']);
  let up = top && bottom ? top.clone().sub(bottom) : new THREE.Vector3(0, 1, 0);
  up.addScaledVector(front, -up.dot(front));
  if (up.lengthSq() < 1e-12) up = Math.abs(front.y) < 0.9 ? new THREE.Vector3(0, 1, 0) : new THREE.Vector3(0, 0, 1);
  return { front, up: up.normalize() };
}

function frameMesh() {
  const box = new THREE.Box3().setFromObject(state.mesh);
  const centre = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3()).length();
  const { front, up } = faceAxes();
  home = { target: centre, position: centre.clone().addScaledVector(front, size * 1.5), up };
  camera.near = size / 100;
  camera.far = size * 100;
  resetView();
}
function resetView() {
  if (!home) return;
  controls.target.copy(home.target);
  camera.position.copy(home.position);
  camera.up.copy(home.up);
  // OrbitControls keeps the up axis it was built with; orbit about the face's up instead.
  if (controls._quat) {
    controls._quat.setFromUnitVectors(camera.up, new THREE.Vector3(0, 1, 0));
    controls._quatInverse.copy(controls._quat).invert();
  }
  camera.updateProjectionMatrix();
  controls.update();
  requestRender();
}

// --- rig evaluation -----------------------------------------------------------------------------
function applyWeights() {
  state.activations = correctiveActivations(state.superpose, state.weights);
  const infl = state.mesh.morphTargetInfluences;
  for (const s of state.superpose.shapes) infl[s.target] = state.weights[s.name] ?? 0;
  for (const c of state.superpose.correctives || []) infl[c.target] = state.activations[c.name];
  for (const s of state.shapes) {
    s.input.value = String(state.weights[s.name] ?? 0);
    s.value.textContent = (state.weights[s.name] ?? 0).toFixed(2);
  }
  for (const m of state.meters) {
    const a = state.activations[m.name];
    m.bar.style.width = `${(100 * Math.max(0, Math.min(1, a))).toFixed(1)}%`;
    m.value.textContent = a.toFixed(3);
  }
  requestRender();
}

function setWeight(name, value, fromUser = true) {
  const v = Math.max(0, Math.min(1, Number(value)));
  state.weights[name] = v;
  if (fromUser && state.linked) {
    const twin = name.endsWith('_L') ? name.slice(0, -2) + '_R' : name.endsWith('_R') ? name.slice(0, -2) + '_L' : null;
    if (twin && twin in state.weights) state.weights[twin] = v;
  }
  applyWeights();
}

// Evaluated position (metres, world frame) of glTF vertex i, as the vertex shader computes it.
function vertexWorld(i) {
  const g = state.mesh.geometry;
  const p = new THREE.Vector3().fromBufferAttribute(g.attributes.position, i);
  const morphs = g.morphAttributes.position || [];
  const infl = state.mesh.morphTargetInfluences;
  for (let k = 0; k < morphs.length; ++k) {
    if (!infl[k]) continue;
    p.addScaledVector(new THREE.Vector3().fromBufferAttribute(morphs[k], i), infl[k]);
  }
  return state.mesh.localToWorld(p);
}
// Largest displacement (metres) of the evaluated mesh from the neutral.
function maxDisplacement() {
  const g = state.mesh.geometry;
  const n = g.attributes.position.count;
  const morphs = g.morphAttributes.position || [];
  const infl = state.mesh.morphTargetInfluences;
  let best = 0;
  const d = new THREE.Vector3(), t = new THREE.Vector3();
  for (let i = 0; i < n; ++i) {
    d.set(0, 0, 0);
    for (let k = 0; k < morphs.length; ++k) if (infl[k]) d.addScaledVector(t.fromBufferAttribute(morphs[k], i), infl[k]);
    best = Math.max(best, d.length());
  }
  return best;
}

// --- UI -----------------------------------------------------------------------------------------
function sideOf(name, rigShape) {
  if (rigShape && rigShape.side) return rigShape.side;
  if (name.endsWith('_L')) return 'L';
  if (name.endsWith('_R')) return 'R';
  return 'centre';
}

function buildSliders() {
  const rigShapes = new Map(((state.rigJson && state.rigJson.shapes) || []).map((s) => [s.name, s]));
  const groups = new Map();
  for (const s of state.superpose.shapes) {
    const region = s.region || rigShapes.get(s.name)?.region || 'other';
    const side = sideOf(s.name, rigShapes.get(s.name));
    const key = `${region} · ${side === 'L' ? 'left' : side === 'R' ? 'right' : 'centre'}`;
    if (!groups.has(key)) groups.set(key, []);
    groups.get(key).push(s);
    state.weights[s.name] = 0;
  }
  const root = $('sliders');
  root.textContent = '';
  state.shapes = [];
  for (const [key, list] of groups) {
    const fs = document.createElement('fieldset');
    const lg = document.createElement('legend');
    lg.textContent = key;
    fs.appendChild(lg);
    for (const s of list) {
      const row = document.createElement('label');
      row.className = 'slider';
      row.dataset.shape = s.name;
      const name = document.createElement('span');
      name.className = 'name';
      const code = document.createElement('b');
      code.textContent = s.name;
      name.append(code, ` ${s.label || ''}`);
      name.title = `${s.name} ${s.label || ''}`;
      const input = document.createElement('input');
      Object.assign(input, { type: 'range', min: '0', max: '1', step: '0.01', value: '0' });
      input.id = `slider-${s.name}`;
      input.dataset.shape = s.name;
      const value = document.createElement('span');
      value.className = 'value';
      value.textContent = '0.00';
      input.addEventListener('input', () => setWeight(s.name, input.value));
      input.addEventListener('focus', () => select(s.name));
      row.append(name, input, value);
      fs.appendChild(row);
      state.shapes.push({ name: s.name, input, value, row });
    }
    root.appendChild(fs);
  }
  const meters = $('meters');
  meters.textContent = '';
  state.meters = [];
  for (const c of state.superpose.correctives || []) {
    const row = document.createElement('div');
    row.className = 'meter';
    row.dataset.corrective = c.name;
    const name = document.createElement('span');
    name.className = 'name';
    name.textContent = c.name;
    name.title = `${c.driver.kind} of ${c.driver.inputs.map((i) => i.shape ?? i.corrective).join(', ')}`;
    const track = document.createElement('span');
    track.className = 'track';
    const bar = document.createElement('span');
    bar.className = 'bar';
    track.appendChild(bar);
    const value = document.createElement('span');
    value.className = 'value';
    row.append(name, track, value);
    meters.appendChild(row);
    state.meters.push({ name: c.name, bar, value });
  }
  $('rule').textContent = `rule: ${state.superpose.rule}`;
}

function select(name) {
  state.selected = name;
  for (const s of state.shapes) s.row.classList.toggle('selected', s.name === name);
}

function buildPresets() {
  const sel = $('preset');
  sel.textContent = '';
  const none = document.createElement('option');
  none.value = '';
  none.textContent = state.captures.length ? '(capture preset)' : '(no captures: run view with --session)';
  sel.appendChild(none);
  for (const c of state.captures) {
    const o = document.createElement('option');
    o.value = c.name;
    o.textContent = c.name + (c.scan ? ' · scan' : '') + (c.residual ? ' · residual' : '');
    sel.appendChild(o);
  }
  sel.addEventListener('change', () => setCapture(sel.value || null));
}

async function setCapture(name) {
  const c = state.captures.find((x) => x.name === name) || null;
  state.capture = c;
  $('preset').value = c ? c.name : '';
  if (c) {
    for (const s of state.superpose.shapes) state.weights[s.name] = c.activations[s.name] ?? 0;
    applyWeights();
  }
  await loadOverlay();
  await loadResidual();
  updateToggles();
}

// --- overlay and heatmap ------------------------------------------------------------------------
const plyLoader = new PLYLoader();
async function loadOverlay() {
  if (state.overlay) {
    scene.remove(state.overlay);
    state.overlay.geometry.dispose();
    state.overlay = null;
  }
  const c = state.capture;
  if (!c || !c.scan) return;
  const buf = await (await fetchOk(c.scan, 'aligned scan')).arrayBuffer();
  const g = plyLoader.parse(buf);
  // The scan is in rig units in the neutral scan's frame; the glTF scene is in metres with the
  // centre on the node, so the scan is scaled to metres and placed at the scene's origin.
  const s = state.superpose.metres_per_unit;
  g.scale(s, s, s);
  const obj = g.index
    ? new THREE.Mesh(g, new THREE.MeshBasicMaterial({ color: 0x66ccff, transparent: true, opacity: 0.35, depthWrite: false }))
    : new THREE.Points(g, new THREE.PointsMaterial({ color: 0x66ccff, size: 1.5, sizeAttenuation: false }));
  if (g.index) g.computeVertexNormals();
  obj.name = 'scan-overlay';
  obj.visible = state.overlayOn;
  state.overlay = obj;
  scene.add(obj);
  requestRender();
}

// A colour from 0 (blue) through green to red at `max` mm.
function heatColour(t, out) {
  const x = Math.max(0, Math.min(1, t));
  return out.setHSL((1 - x) * 0.66, 0.9, 0.5);
}

async function loadResidual() {
  state.residual = null;
  const c = state.capture;
  if (c && c.residual) {
    const j = await (await fetchOk(c.residual, 'residual distances')).json();
    const d = j.distances_mm || j.distances;
    const nRig = state.superpose.vertex_count;
    if (!Array.isArray(d) || d.length !== nRig)
      throw new Error(`${c.residual}: distances_mm: expected ${nRig} per-vertex distances, found ${Array.isArray(d) ? d.length : 'none'}`);
    state.residual = { d, max: j.max_mm ?? Math.max(1e-9, ...d) };
  }
  paintHeat();
}

function paintHeat() {
  const g = state.mesh.geometry;
  const on = state.heatOn && state.residual;
  if (on) {
    const n = g.attributes.position.count;
    const map = state.superpose.vertex_map;
    const colours = new Float32Array(n * 3);
    const col = new THREE.Color();
    for (let i = 0; i < n; ++i) {
      const v = map ? map[i] : i;
      const dv = state.residual.d[v];
      if (dv === null || dv < 0) col.setRGB(0.45, 0.45, 0.45).toArray(colours, i * 3);  // no correspondence
      else heatColour(dv / state.residual.max, col).toArray(colours, i * 3);
    }
    g.setAttribute('color', new THREE.BufferAttribute(colours, 3));
    material.color.set(0xffffff);
    $('colourbar-max').textContent = `${state.residual.max.toFixed(2)} mm`;
  } else {
    material.color.set(0xd9b8a0);
  }
  material.vertexColors = Boolean(on);
  material.needsUpdate = true;
  $('colourbar').hidden = !on;
  requestRender();
}

function updateToggles() {
  const c = state.capture;
  $('overlay').disabled = !(c && c.scan);
  $('heatmap').disabled = !(c && c.residual);
}

function setOverlay(on) {
  state.overlayOn = on;
  $('overlay').checked = on;
  if (state.overlay) state.overlay.visible = on;
  requestRender();
}
function setHeatmap(on) {
  state.heatOn = on;
  $('heatmap').checked = on;
  paintHeat();
}
function setFlat(on) {
  material.flatShading = on;
  material.needsUpdate = true;
  $('flat').checked = on;
  requestRender();
}

function screenshot() {
  renderer.render(scene, camera);
  const url = renderer.domElement.toDataURL('image/png');
  const a = document.createElement('a');
  a.href = url;
  a.download = `superpose-${state.capture ? state.capture.name : 'rig'}.png`;
  a.click();
  return url;
}

function resetAll() {
  for (const k of Object.keys(state.weights)) state.weights[k] = 0;
  applyWeights();
}

window.addEventListener('keydown', (e) => {
  if (e.target && e.target.tagName === 'SELECT') return;
  if (e.key === '0') {
    resetAll();
    e.preventDefault();
    return;
  }
  const step = { ArrowUp: 0.05, ArrowRight: 0.05, ArrowDown: -0.05, ArrowLeft: -0.05 }[e.key];
  if (step !== undefined && state.selected) {
    setWeight(state.selected, (state.weights[state.selected] ?? 0) + step);
    e.preventDefault();
  }
});

// --- load ---------------------------------------------------------------------------------------
async function main() {
  const manifest = (await fetchOptionalJson(params.get('manifest') || 'viewer.json')) || {};
  const glbUrl = params.get('glb') || manifest.glb || 'rig.glb';
  const rigUrl = params.get('rig') || manifest.rig || 'rig.json';
  state.captures = manifest.captures || [];
  status(`loading ${glbUrl}`);
  const [buf, rigJson] = await Promise.all([
    fetchOk(glbUrl, 'the rig .glb').then((r) => r.arrayBuffer()),
    fetchOptionalJson(rigUrl),
  ]);
  state.rigJson = rigJson;
  api.timings = { fetched: performance.now() };
  const json = glbJson(buf);
  const ext = json.meshes?.[0]?.extras?.superpose;
  if (!ext) throw new Error(`${glbUrl}: meshes[0].extras.superpose missing (not a superpose export)`);
  state.superpose = ext;
  const gltf = await new GLTFLoader().parseAsync(buf, '');
  gltf.scene.traverse((o) => {
    if (o.isMesh && !state.mesh) state.mesh = o;
  });
  if (!state.mesh) throw new Error(`${glbUrl}: no mesh`);
  api.timings.parsed = performance.now();
  state.mesh.material = material;
  scene.add(gltf.scene);
  buildSliders();
  buildPresets();
  updateToggles();
  $('link').addEventListener('change', (e) => (state.linked = e.target.checked));
  $('flat').addEventListener('change', (e) => setFlat(e.target.checked));
  $('overlay').addEventListener('change', (e) => setOverlay(e.target.checked));
  $('heatmap').addEventListener('change', (e) => setHeatmap(e.target.checked));
  $('reset-view').addEventListener('click', resetView);
  $('reset-all').addEventListener('click', resetAll);
  $('screenshot').addEventListener('click', screenshot);
  applyWeights();
  resize();
  frameMesh();
  const n = state.superpose.shapes.length, nc = (state.superpose.correctives || []).length;
  status(`${n} muscle actions, ${nc} correctives, ${state.captures.length} captures · ${state.superpose.vertex_count} vertices`);
  await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
  api.ready = true;
}

// The test API (tests/apps/test_viewer.mjs): state readers and the same setters the UI uses.
Object.assign(api, {
  shapes: () => state.superpose.shapes.map((s) => s.name),
  correctives: () => (state.superpose.correctives || []).map((c) => ({ name: c.name, members: c.members, driver: c.driver })),
  captures: () => state.captures.map((c) => c.name),
  weights: () => ({ ...state.weights }),
  meters: () => Object.fromEntries(state.meters.map((m) => [m.name, Number(m.value.textContent)])),
  activations: () => ({ ...state.activations }),
  setWeights: (w) => {
    for (const s of state.superpose.shapes) state.weights[s.name] = w[s.name] ?? 0;
    applyWeights();
  },
  setCapture,
  setOverlay,
  setHeatmap,
  setFlat,
  overlayVisible: () => Boolean(state.overlay && state.overlay.visible),
  overlayPoints: () => (state.overlay ? state.overlay.geometry.attributes.position.count : 0),
  heatmapOn: () => Boolean(material.vertexColors && state.mesh.geometry.attributes.color),
  vertexWorld: (i) => vertexWorld(i).toArray(),
  // Rig vertex i (glTF vertices are split at UV seams; vertex_map maps them back).
  rigVertexWorld: (i) => {
    const map = state.superpose.vertex_map;
    const o = map ? map.indexOf(i) : i;
    if (o < 0) throw new Error(`rig vertex ${i} not in vertex_map`);
    return vertexWorld(o).toArray();
  },
  maxDisplacement,
  screenshot,
  renderNow: () => new Promise((r) => { requestRender(); requestAnimationFrame(() => requestAnimationFrame(r)); }),
});

main().catch((e) => {
  api.error = String(e && e.message ? e.message : e);
  status(api.error, true);
  console.error(e);
});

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
const api = { ready: false, error: null, timings: {} };
window.superposeViewer = api;
// Load timings (ms since navigation start, performance.now()), read by the test.
const mark = (name) => { api.timings[name] = performance.now(); };
mark('script');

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
// The canvas gets its size before the context exists: the drawing buffer is allocated once (a
// resize reallocates it, slow in software WebGL). screenshot() renders right before reading the
// canvas, so the drawing buffer need not be preserved between frames.
$('view').width = $('view').clientWidth;
$('view').height = $('view').clientHeight;
// ?aa=0 turns multisampling off (a lighter frame in software WebGL).
const renderer = new THREE.WebGLRenderer({ canvas: $('view'), antialias: params.get('aa') !== '0' });
if (window.devicePixelRatio !== 1) renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
mark('context');
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x2a2d33);
const camera = new THREE.PerspectiveCamera(30, 1, 0.001, 100);
const controls = new OrbitControls(camera, renderer.domElement);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 1.6));
const key = new THREE.DirectionalLight(0xffffff, 1.8);
scene.add(key);
scene.add(key.target);
// Phong, not MeshStandardMaterial: its shaders compile in about half the time in software WebGL
// (SwiftShader), and a skin without textures looks the same.
const material = new THREE.MeshPhongMaterial({ color: 0xd9b8a0, specular: 0x1a1a1a, shininess: 12, flatShading: false });
let home = null;
let pending = false;

// Sizing the canvas reallocates its drawing buffer: only when the size changed.
function resize() {
  const el = renderer.domElement;
  const w = el.clientWidth, h = el.clientHeight;
  const r = renderer.getPixelRatio();
  if (el.width !== Math.floor(w * r) || el.height !== Math.floor(h * r)) renderer.setSize(w, h, false);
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
    const first = state.mesh && state.firstRenderMs === null;
    if (first) mark('render_start');
    renderer.render(scene, camera);
    if (first) {
      mark('render_returned');
      // Wait for the frame itself (render() only queues the GPU work): a one-pixel read-back.
      const gl = renderer.getContext();
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
      mark('drawn');
      renderer.domElement.style.visibility = '';
      state.firstRenderMs = api.timings.drawn;
      api.firstRenderMs = state.firstRenderMs;
    }
  });
}
controls.addEventListener('change', requestRender);
window.addEventListener('resize', resize);
resize();  // the drawing buffer is allocated while the rig downloads
mark('canvas');

// --- morph targets ------------------------------------------------------------------------------
// The morph targets are taken out of the geometry and applied by a few lines added to the
// material's vertex shader: one RGBA float texture array (a layer per target: the position
// deltas of every vertex, then the normal deltas) built with typed-array copies straight from the
// loaded accessors, and a uniform array of influences. three's own morph path would build the
// same texture with a per-vertex loop of generic attribute reads (the largest single cost of the
// first frame in SwiftShader) and redo it for every geometry it sees.
const morph = { count: 0, n: 0, hasNormals: false, positions: [], normals: [], influences: new Float32Array(1), texture: null, width: 1 };

function vec3Array(attr) {
  if (!attr.isInterleavedBufferAttribute && attr.itemSize === 3 && attr.array instanceof Float32Array && !attr.normalized)
    return attr.array;
  const out = new Float32Array(attr.count * 3);
  for (let i = 0; i < attr.count; ++i) {
    out[3 * i] = attr.getX(i);
    out[3 * i + 1] = attr.getY(i);
    out[3 * i + 2] = attr.getZ(i);
  }
  return out;
}

// The shader's shape (target and vertex count, normal deltas or not) from the .glb's JSON, before
// the geometry is parsed: the program is compiled from it while the loader runs.
function morphLayout(gltfJson) {
  const prim = gltfJson.meshes?.[0]?.primitives?.[0] || {};
  const targets = prim.targets || [];
  morph.count = targets.length;
  morph.n = gltfJson.accessors?.[prim.attributes?.POSITION]?.count ?? 0;
  morph.hasNormals = targets.length > 0 && targets.every((t) => t.NORMAL !== undefined);
  morph.influences = new Float32Array(Math.max(1, morph.count));
}
function compileEarly() {
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.Float32BufferAttribute(new Float32Array(9), 3));
  g.setAttribute('normal', new THREE.Float32BufferAttribute(new Float32Array(9), 3));
  const proxy = new THREE.Mesh(g, material);
  scene.add(proxy);
  renderer.compile(scene, camera);
  scene.remove(proxy);
  g.dispose();
}

function takeMorphTargets(geometry) {
  const pos = geometry.morphAttributes.position || [];
  const nrm = geometry.morphAttributes.normal || [];
  const n = geometry.attributes.position.count;
  const hasNormals = pos.length > 0 && nrm.length === pos.length;
  if (pos.length !== morph.count || n !== morph.n || hasNormals !== morph.hasNormals) {
    // Not what the JSON said (not a superpose export?): compile again for what the geometry holds.
    Object.assign(morph, { count: pos.length, n, hasNormals, influences: new Float32Array(Math.max(1, pos.length)) });
    material.needsUpdate = true;
  }
  morph.positions = pos.map(vec3Array);
  morph.normals = hasNormals ? nrm.map(vec3Array) : [];
  geometry.morphAttributes = {};
  if (!morph.count) return;
  const texels = n * (morph.normals.length ? 2 : 1);
  const max = renderer.capabilities.maxTextureSize;
  const width = Math.min(texels, max), height = Math.ceil(texels / width);
  const layer = width * height * 4;
  const data = new Float32Array(layer * morph.count);
  for (let k = 0; k < morph.count; ++k) {
    const o = layer * k, p = morph.positions[k], q = morph.normals[k];
    for (let i = 0, j = o; i < n; ++i, j += 4) {
      data[j] = p[3 * i];
      data[j + 1] = p[3 * i + 1];
      data[j + 2] = p[3 * i + 2];
    }
    if (q) {
      for (let i = 0, j = o + 4 * n; i < n; ++i, j += 4) {
        data[j] = q[3 * i];
        data[j + 1] = q[3 * i + 1];
        data[j + 2] = q[3 * i + 2];
      }
    }
  }
  const texture = new THREE.DataArrayTexture(data, width, height, morph.count);
  texture.type = THREE.FloatType;
  texture.needsUpdate = true;
  morph.texture = texture;
  morph.width = width;
  morphUniforms.spMorphTex.value = texture;
  morphUniforms.spMorphInfl.value = morph.influences;
  morphUniforms.spMorphWidth.value = width;
}

const morphUniforms = { spMorphTex: { value: null }, spMorphInfl: { value: null }, spMorphWidth: { value: 1 } };
material.onBeforeCompile = (shader) => {
  if (!morph.count) return;
  morphUniforms.spMorphInfl.value = morph.influences;
  Object.assign(shader.uniforms, morphUniforms);
  const normals = morph.hasNormals;
  shader.vertexShader = shader.vertexShader
    .replace('#include <common>', `#include <common>
#define SP_MORPHS ${morph.count}
#define SP_VERTICES ${morph.n}
uniform highp sampler2DArray spMorphTex;
uniform float spMorphInfl[SP_MORPHS];
uniform int spMorphWidth;
vec3 spMorph(const in int texel, const in int layer) {
  int y = texel / spMorphWidth;
  return texelFetch(spMorphTex, ivec3(texel - y * spMorphWidth, y, layer), 0).xyz;
}`)
    .replace('#include <beginnormal_vertex>', `#include <beginnormal_vertex>
${normals ? 'for (int i = 0; i < SP_MORPHS; ++i) if (spMorphInfl[i] != 0.0) objectNormal += spMorphInfl[i] * spMorph(SP_VERTICES + gl_VertexID, i);' : ''}`)
    .replace('#include <begin_vertex>', `#include <begin_vertex>
for (int i = 0; i < SP_MORPHS; ++i) if (spMorphInfl[i] != 0.0) transformed += spMorphInfl[i] * spMorph(gl_VertexID, i);`);
};
material.customProgramCacheKey = () => `superpose-morph-${morph.count}-${morph.n}-${morph.hasNormals}`;

// The rig keeps the scan's frame, so the view is found from the rig itself: the face looks along
// its mean normal, and up runs from the mouth and chin actions' region to the brows'.
function faceAxes() {
  const g = state.mesh.geometry;
  const pos = vec3Array(g.attributes.position), nrm = g.attributes.normal ? vec3Array(g.attributes.normal) : null;
  const front = new THREE.Vector3();
  if (nrm) for (let i = 0; i < nrm.length; i += 3) front.x += nrm[i], front.y += nrm[i + 1], front.z += nrm[i + 2];
  if (front.lengthSq() === 0) front.set(0, 0, 1);
  front.normalize();
  const centroid = (regions) => {
    const c = new THREE.Vector3();
    let total = 0;
    for (const s of state.superpose.shapes) {
      if (!regions.includes(s.region)) continue;
      const m = morph.positions[s.target];
      if (!m) continue;
      for (let i = 0; i < m.length; i += 3) {
        const w = Math.hypot(m[i], m[i + 1], m[i + 2]);
        if (w > 0) {
          c.x += w * pos[i], c.y += w * pos[i + 1], c.z += w * pos[i + 2];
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
  const infl = morph.influences;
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
  const p = new THREE.Vector3().fromBufferAttribute(state.mesh.geometry.attributes.position, i);
  for (let k = 0; k < morph.count; ++k) {
    const w = morph.influences[k], d = morph.positions[k];
    if (w) p.x += w * d[3 * i], p.y += w * d[3 * i + 1], p.z += w * d[3 * i + 2];
  }
  return state.mesh.localToWorld(p);
}
// Largest displacement (metres) of the evaluated mesh from the neutral.
function maxDisplacement() {
  const d = new Float32Array(morph.n * 3);
  for (let k = 0; k < morph.count; ++k) {
    const w = morph.influences[k], m = morph.positions[k];
    if (w) for (let j = 0; j < d.length; ++j) d[j] += w * m[j];
  }
  let best = 0;
  for (let j = 0; j < d.length; j += 3) best = Math.max(best, Math.hypot(d[j], d[j + 1], d[j + 2]));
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
  // The three files are asked for at once (index.html preloads them under their default names);
  // a manifest naming other files is followed.
  const glbOf = (m) => params.get('glb') || m.glb || 'rig.glb';
  const rigOf = (m) => params.get('rig') || m.rig || 'rig.json';
  const fetchGlb = (url) => fetchOk(url, 'the rig .glb').then((r) => r.arrayBuffer());
  const early = { glb: glbOf({}), rig: rigOf({}) };
  const earlyGlb = fetchGlb(early.glb), earlyRig = fetchOptionalJson(early.rig);
  earlyGlb.catch(() => {});
  const manifest = (await fetchOptionalJson(params.get('manifest') || 'viewer.json')) || {};
  const glbUrl = glbOf(manifest), rigUrl = rigOf(manifest);
  state.captures = manifest.captures || [];
  mark('manifest');
  status(`loading ${glbUrl}`);
  const [buf, rigJson] = await Promise.all([
    glbUrl === early.glb ? earlyGlb : fetchGlb(glbUrl),
    rigUrl === early.rig ? earlyRig : fetchOptionalJson(rigUrl),
  ]);
  state.rigJson = rigJson;
  mark('fetched');
  const json = glbJson(buf);
  const ext = json.meshes?.[0]?.extras?.superpose;
  if (!ext) throw new Error(`${glbUrl}: meshes[0].extras.superpose missing (not a superpose export)`);
  state.superpose = ext;
  // The shaders go to the GPU process now and compile there while the geometry is parsed and the
  // morph texture built on this thread.
  morphLayout(json);
  compileEarly();
  mark('compile_issued');
  const gltf = await new GLTFLoader().parseAsync(buf, '');
  gltf.scene.traverse((o) => {
    if (o.isMesh && !state.mesh) state.mesh = o;
  });
  if (!state.mesh) throw new Error(`${glbUrl}: no mesh`);
  mark('parsed');
  takeMorphTargets(state.mesh.geometry);
  state.mesh.morphTargetInfluences = undefined;
  state.mesh.frustumCulled = false;  // the bounds are the neutral's; the targets move it
  state.mesh.material = material;
  scene.add(gltf.scene);
  renderer.initTexture(morph.texture || new THREE.DataArrayTexture());
  mark('morph');
  // The first frame, then the panels.
  frameMesh();
  mark('framed');
  await new Promise((r) => requestAnimationFrame(r));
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
  mark('ui');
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
  vertexCount: () => morph.n,
  targetCount: () => morph.count,
  programs: () => renderer.info.programs.length,
  // Median over k rig vertices (evaluated, spread over the mesh) of the distance in mm to the
  // nearest overlay vertex: how well the overlay sits on the rig.
  overlayNearestMm: (k) => {
    if (!state.overlay) return Infinity;
    const p = state.overlay.geometry.attributes.position.array;
    const d = [];
    for (let s = 0; s < k; ++s) {
      const x = vertexWorld(Math.floor((s * morph.n) / k));
      let best = Infinity;
      for (let j = 0; j < p.length; j += 3) best = Math.min(best, (p[j] - x.x) ** 2 + (p[j + 1] - x.y) ** 2 + (p[j + 2] - x.z) ** 2);
      d.push(Math.sqrt(best) * 1000);
    }
    d.sort((a, b) => a - b);
    return d[Math.floor(d.length / 2)];
  },
  screenshot,
  renderNow: () => new Promise((r) => { requestRender(); requestAnimationFrame(() => requestAnimationFrame(r)); }),
});

main().catch((e) => {
  api.error = String(e && e.message ? e.message : e);
  status(api.error, true);
  console.error(e);
});

// The superpose rig viewer: one slider per muscle action, the correctives as read-only meters driven
// by the rig's rule (rule.js), capture presets, the aligned scan as an overlay and the residual
// heatmap when the folder has them. Loads viewer.json (written by `superpose view`) or, without it,
// rig.glb + rig.json (fetched by index.html's inline loader, loader.js); URL parameters ?glb=,
// ?rig=, ?manifest= override the names.
import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import { PLYLoader } from 'three/examples/jsm/loaders/PLYLoader.js';
import { readGlb } from './glb.js';
import { fetchFiles } from './loader.js';
import { correctiveActivations } from './rule.js';

const params = new URLSearchParams(location.search);
const $ = (id) => document.getElementById(id);
const state = {
  superpose: null, mesh: null, shapes: [], weights: {}, activations: {}, selected: null, linked: true,
  captures: [], capture: null, overlay: null, overlayOn: false, heatOn: false, residual: null,
  firstRenderMs: null, rigJson: null, renderer: '',
};
const api = { ready: false, error: null, timings: {} };
window.superposeViewer = api;
// Load timings (ms since navigation start, performance.now()), read by the test.
const mark = (name, at = performance.now()) => { api.timings[name] = at; };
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

// --- scene ---------------------------------------------------------------------------------------
// The context (WebGL2, three's default attributes), on the canvas sized to its CSS box first: the
// drawing buffer is allocated once (a resize reallocates it, slow in software WebGL).
// Multisampling only on a GPU: in software WebGL (SwiftShader, llvmpipe) a 4x multisampled frame
// of the rig costs about twice one without (and its drawing buffer 120 ms more to allocate), so
// there the context has none. ?aa=1 asks for it anyway, ?aa=0 never. screenshot() renders right
// before reading the canvas, so the drawing buffer need not be preserved between frames.
const pixelRatio = window.devicePixelRatio !== 1 ? Math.min(window.devicePixelRatio, 2) : 1;
const contextAttributes = {
  alpha: false, depth: true, stencil: false, premultipliedAlpha: true, preserveDrawingBuffer: false,
  powerPreference: 'default', failIfMajorPerformanceCaveat: false,
};
function rendererName(gl) {
  const info = gl.getExtension('WEBGL_debug_renderer_info');
  return String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
}
const softwareRenderer = (name) => /swiftshader|llvmpipe|softpipe|software|basic render/i.test(name);
function makeContext() {
  let canvas = $('view');
  const size = (c) => {
    c.width = Math.floor(c.clientWidth * pixelRatio);
    c.height = Math.floor(c.clientHeight * pixelRatio);
  };
  size(canvas);
  const aa = params.get('aa');
  if (aa === '1') return canvas.getContext('webgl2', { ...contextAttributes, antialias: true });
  const gl = canvas.getContext('webgl2', { ...contextAttributes, antialias: false });
  if (!gl || aa === '0' || softwareRenderer(rendererName(gl))) return gl;
  // A GPU: a new canvas for a multisampled context (a canvas keeps its first context's attributes).
  gl.getExtension('WEBGL_lose_context')?.loseContext();
  const fresh = canvas.cloneNode(false);
  canvas.replaceWith(fresh);
  canvas = fresh;
  size(canvas);
  return canvas.getContext('webgl2', { ...contextAttributes, antialias: true });
}
const gl0 = makeContext();
if (!gl0) {
  status('WebGL 2 is not available in this browser', true);
  throw new Error('WebGL 2 is not available in this browser');
}
state.renderer = rendererName(gl0);
const renderer = new THREE.WebGLRenderer({ canvas: $('view'), context: gl0 });
if (pixelRatio !== 1) renderer.setPixelRatio(pixelRatio);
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
// (SwiftShader), and a skin without textures looks the same. The morph targets are evaluated on
// this thread (evaluateMorph), so the program is three's plain Phong one.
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
// One frame: the mesh evaluated at the current weights when they changed, then drawn.
function draw() {
  if (morph.dirty) evaluateMorph();
  key.position.copy(camera.position);
  key.target.position.copy(controls.target);
  renderer.render(scene, camera);
}
function requestRender() {
  if (pending) return;
  pending = true;
  requestAnimationFrame(() => {
    pending = false;
    const first = state.mesh && state.firstRenderMs === null;
    if (first) mark('render_start');
    draw();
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
resize();

// The program of the first frame, compiled and drawn once while the rig downloads, on a grid of
// about as many triangles as a face rig (16k) with the rig mesh's attributes (position, normal),
// index type (uint32), material and lights: the GPU process compiles and links it, and SwiftShader
// builds its draw routines and whatever its first large draw sets up (after a three-vertex
// stand-in the rig's first draw was 150-400 ms slower than its second; after the grid it costs
// what a later frame does, 50-100 ms on the loaded 2-core machine). Nothing waits for this draw
// here; the canvas is hidden until the rig's frame.
function warmUp() {
  const g = new THREE.PlaneGeometry(0.02, 0.02, 90, 90);  // ~30 pixels across: the setup, not the raster
  g.deleteAttribute('uv');
  g.setIndex(new THREE.BufferAttribute(new Uint32Array(g.index.array), 1));
  const proxy = new THREE.Mesh(g, material);
  proxy.position.z = -1;  // in front of the camera as it is before framing
  proxy.frustumCulled = false;
  scene.add(proxy);
  renderer.render(scene, camera);
  renderer.getContext().flush();
  scene.remove(proxy);
  g.dispose();
}

// --- morph targets ------------------------------------------------------------------------------
// Evaluated on this thread: positions = neutral + sum of influence * delta over the targets with a
// non-zero influence, normals from the evaluated faces (area-weighted, accumulated on the rig's
// vertices through vertex_map so that the copies of a vertex split at a UV seam share one normal,
// as the exporter computes them). The viewer's .glb has no normal deltas (superpose view writes
// it with GltfExportOptions::target_normals = false), the first frame (all weights 0) needs no
// delta at all, and the program stays three's plain Phong one. 36 targets of 8060 vertices
// evaluate in a few ms per frame.
const morph = {
  count: 0, n: 0, positions: [], influences: new Float32Array(1), base: null, baseNormals: null,
  map: null, rigCount: 0, acc: null, dirty: false, neutral: true,
};

function vertexNormals(pos, index, out) {
  const map = morph.map;
  const acc = morph.acc || (morph.acc = new Float32Array(3 * morph.rigCount));
  acc.fill(0);
  for (let f = 0; f < index.length; f += 3) {
    const a = index[f], b = index[f + 1], c = index[f + 2];
    const a3 = 3 * a, b3 = 3 * b, c3 = 3 * c;
    const ux = pos[b3] - pos[a3], uy = pos[b3 + 1] - pos[a3 + 1], uz = pos[b3 + 2] - pos[a3 + 2];
    const vx = pos[c3] - pos[a3], vy = pos[c3 + 1] - pos[a3 + 1], vz = pos[c3 + 2] - pos[a3 + 2];
    const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
    for (const v of [map ? map[a] : a, map ? map[b] : b, map ? map[c] : c]) {
      acc[3 * v] += nx;
      acc[3 * v + 1] += ny;
      acc[3 * v + 2] += nz;
    }
  }
  for (let o = 0; o < morph.n; ++o) {
    const r = 3 * (map ? map[o] : o);
    const x = acc[r], y = acc[r + 1], z = acc[r + 2];
    const len = Math.sqrt(x * x + y * y + z * z);
    if (len > 0) {
      out[3 * o] = x / len;
      out[3 * o + 1] = y / len;
      out[3 * o + 2] = z / len;
    } else {
      out[3 * o] = 0;
      out[3 * o + 1] = 0;
      out[3 * o + 2] = 1;
    }
  }
  return out;
}

function evaluateMorph() {
  morph.dirty = false;
  const g = state.mesh.geometry;
  const pos = g.attributes.position.array, nrm = g.attributes.normal.array;
  pos.set(morph.base);
  let moved = false;
  for (let k = 0; k < morph.count; ++k) {
    const w = morph.influences[k];
    if (!w) continue;
    moved = true;
    const d = morph.positions[k];
    for (let j = 0; j < pos.length; ++j) pos[j] += w * d[j];
  }
  if (!moved && morph.neutral) return;  // as it is
  if (moved) vertexNormals(pos, g.index.array, nrm);
  else nrm.set(morph.baseNormals);
  morph.neutral = !moved;
  g.attributes.position.needsUpdate = true;
  g.attributes.normal.needsUpdate = true;
}

// The mesh from the superpose .glb (glb.js): the neutral as the geometry (its positions and normals
// copied: they are evaluated in place), the targets' position deltas kept as views into the file.
function buildMesh(glb, ext) {
  const n = glb.count;
  const map = ext.vertex_map || null;
  const rigCount = ext.vertex_count ?? n;
  if (map && (map.length !== n || map.some((v) => !(v >= 0 && v < rigCount))))
    throw new Error(`extras.superpose.vertex_map: expected ${n} rig vertex indices below ${rigCount}`);
  if (!map && rigCount !== n) throw new Error(`extras.superpose.vertex_count ${rigCount} but the mesh has ${n} vertices and no vertex_map`);
  Object.assign(morph, {
    count: glb.targets.length, n, positions: glb.targets, influences: new Float32Array(Math.max(1, glb.targets.length)),
    base: glb.positions, map: map ? Int32Array.from(map) : null, rigCount, acc: null, dirty: false, neutral: true,
  });
  morph.baseNormals = glb.normals || vertexNormals(glb.positions, glb.indices, new Float32Array(3 * n));
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(glb.positions), 3).setUsage(THREE.DynamicDrawUsage));
  g.setAttribute('normal', new THREE.BufferAttribute(new Float32Array(morph.baseNormals), 3).setUsage(THREE.DynamicDrawUsage));
  g.setIndex(new THREE.BufferAttribute(glb.indices, 1));
  const mesh = new THREE.Mesh(g, material);
  const nd = glb.node;
  if (nd.matrix) new THREE.Matrix4().fromArray(nd.matrix).decompose(mesh.position, mesh.quaternion, mesh.scale);
  if (nd.translation) mesh.position.fromArray(nd.translation);
  if (nd.rotation) mesh.quaternion.fromArray(nd.rotation);
  if (nd.scale) mesh.scale.fromArray(nd.scale);
  mesh.frustumCulled = false;  // the bounds are the neutral's; the targets move it
  return mesh;
}

// The rig keeps the scan's frame, so the view is found from the rig itself: the face looks along
// its mean normal, and up runs from the mouth and chin actions' region to the brows'.
function faceAxes() {
  const pos = morph.base, nrm = morph.baseNormals;
  const front = new THREE.Vector3();
  for (let i = 0; i < nrm.length; i += 3) front.x += nrm[i], front.y += nrm[i + 1], front.z += nrm[i + 2];
  if (front.lengthSq() === 0) front.set(0, 0, 1);
  front.normalize();
  const centroid = (regions) => {
    const c = new THREE.Vector3();
    let total = 0;
    for (const s of state.superpose.shapes) {
      if (!regions.includes(s.region)) continue;
      const m = morph.positions[s.target];
      if (!m) continue;
      for (let i = 0; i < m.length; i += 3 * 5) {  // every 5th vertex: the direction, not the exact centroid
        const w = Math.sqrt(m[i] * m[i] + m[i + 1] * m[i + 1] + m[i + 2] * m[i + 2]);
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
  morph.dirty = true;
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
  const b = morph.base;
  const p = new THREE.Vector3(b[3 * i], b[3 * i + 1], b[3 * i + 2]);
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
  draw();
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
  // The program of the first frame compiles in the GPU process while the files arrive.
  warmUp();
  mark('warm_issued');
  // viewer.json, the .glb and rig.json, fetched by index.html's inline loader in a worker (or here
  // when the page has no loader).
  const files = await (window.superposeFiles || fetchFiles(location.href));
  mark('fetched');
  const origin = performance.timeOrigin;
  for (const [k, t] of Object.entries(files.arrived || {})) mark(`arrived_${k}`, t - origin);
  state.captures = files.manifest.captures || [];
  state.rigJson = files.rigJson;
  const glb = readGlb(files.glb, files.glbUrl);
  const ext = glb.json.meshes?.[0]?.extras?.superpose;
  if (!ext) throw new Error(`${files.glbUrl}: meshes[0].extras.superpose missing (not a superpose export)`);
  state.superpose = ext;
  state.mesh = buildMesh(glb, ext);
  scene.add(state.mesh);
  mark('parsed');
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
  // The test waits for this line instead of polling the page while it loads.
  console.info(`superpose viewer: ready, first frame ${api.firstRenderMs.toFixed(0)} ms after navigation start`);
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
  // The normal the page draws rig vertex i with at the current weights (world frame).
  rigVertexNormal: (i) => {
    if (morph.dirty) evaluateMorph();
    const map = state.superpose.vertex_map;
    const o = map ? map.indexOf(i) : i;
    if (o < 0) throw new Error(`rig vertex ${i} not in vertex_map`);
    const n = new THREE.Vector3().fromBufferAttribute(state.mesh.geometry.attributes.normal, o);
    return n.transformDirection(state.mesh.matrixWorld).toArray();
  },
  maxDisplacement,
  vertexCount: () => morph.n,
  // The WebGL renderer's name and whether the drawing buffer is multisampled (not in software WebGL).
  renderer: () => state.renderer,
  antialias: () => Boolean(renderer.getContext().getContextAttributes().antialias),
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
  console.error(`superpose viewer: error: ${api.error}`, e);
});

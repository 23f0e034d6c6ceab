// A reader for the .glb files superpose writes (io::write_gltf, docs/export.md): the first mesh
// primitive's POSITION, NORMAL and indices, its morph targets' POSITION deltas (dense, sparse or
// without data: all zeros) and the node's translation/rotation/scale. Dense float accessors are
// views into the file's bytes (no copy); NORMAL deltas, when the file has them, are not read (the
// page computes the normals of the evaluated mesh). In place of three's GLTFLoader, which builds
// a scene graph, materials and per-target attributes the page then takes apart again.

// The .glb's JSON chunk (glTF 2.0 binary: 12-byte header, then chunks of length + type + data).
export function glbJson(arrayBuffer) {
  const dv = new DataView(arrayBuffer);
  if (dv.byteLength < 20 || dv.getUint32(0, true) !== 0x46546c67) throw new Error('not a .glb file (magic glTF expected)');
  const length = dv.getUint32(12, true);
  if (dv.getUint32(16, true) !== 0x4e4f534a) throw new Error('.glb: first chunk is not JSON');
  if (20 + length > dv.byteLength) throw new Error('.glb: JSON chunk runs past the end of the file');
  return JSON.parse(new TextDecoder().decode(new Uint8Array(arrayBuffer, 20, length)));
}

const COMPONENTS = { SCALAR: 1, VEC2: 2, VEC3: 3, VEC4: 4 };
const TYPES = { 5121: Uint8Array, 5123: Uint16Array, 5125: Uint32Array, 5126: Float32Array };

// {json, positions, normals, indices, targets: [Float32Array of 3 * count], count, node: {translation,
// rotation, scale}}. Throws an Error naming the field for what it cannot read.
export function readGlb(arrayBuffer, name = 'rig.glb') {
  const json = glbJson(arrayBuffer);
  const dv = new DataView(arrayBuffer);
  const jsonLength = dv.getUint32(12, true);
  const binAt = 20 + jsonLength;
  let bin = null;
  if (binAt + 8 <= dv.byteLength && dv.getUint32(binAt + 4, true) === 0x004e4942) {
    const length = dv.getUint32(binAt, true);
    if (binAt + 8 + length > dv.byteLength) throw new Error(`${name}: BIN chunk runs past the end of the file`);
    bin = { offset: binAt + 8, length };
  }
  const fail = (what) => {
    throw new Error(`${name}: ${what}`);
  };

  // The elements of bufferView `v` from `byteOffset`: a view when aligned and tightly packed, else a copy.
  const elements = (v, byteOffset, Type, count, components) => {
    const view = json.bufferViews?.[v];
    if (!view) fail(`bufferView ${v} missing`);
    if ((view.buffer ?? 0) !== 0 || !bin) fail(`bufferView ${v}: only the .glb's own BIN buffer is supported`);
    const size = Type.BYTES_PER_ELEMENT * components;
    const stride = view.byteStride || size;
    const start = bin.offset + (view.byteOffset || 0) + (byteOffset || 0);
    if (count > 0 && (byteOffset || 0) + stride * (count - 1) + size > view.byteLength) fail(`bufferView ${v}: accessor runs past its end`);
    if (count > 0 && start - bin.offset + stride * (count - 1) + size > bin.length) fail(`bufferView ${v}: runs past the BIN chunk`);
    if (stride === size && start % Type.BYTES_PER_ELEMENT === 0) return new Type(arrayBuffer, start, count * components);
    const out = new Type(count * components);
    for (let i = 0; i < count; ++i) {
      const row = new Type(arrayBuffer.slice(start + i * stride, start + i * stride + size));
      out.set(row, i * components);
    }
    return out;
  };
  const accessor = (i, what) => {
    const a = json.accessors?.[i];
    if (!a) fail(`${what}: accessor ${i} missing`);
    const Type = TYPES[a.componentType], components = COMPONENTS[a.type];
    if (!Type || !components) fail(`${what}: accessor ${i}: componentType ${a.componentType} / type ${a.type} not supported`);
    if (a.normalized) fail(`${what}: accessor ${i}: normalized integers not supported`);
    let data = a.bufferView !== undefined ? elements(a.bufferView, a.byteOffset, Type, a.count, components) : new Type(a.count * components);
    if (a.sparse) {
      if (a.bufferView !== undefined) data = data.slice();  // the file's bytes stay as they are
      const s = a.sparse;
      const IndexType = TYPES[s.indices.componentType];
      if (!IndexType || IndexType === Float32Array) fail(`${what}: accessor ${i}: sparse indices of componentType ${s.indices.componentType}`);
      const idx = elements(s.indices.bufferView, s.indices.byteOffset, IndexType, s.count, 1);
      const val = elements(s.values.bufferView, s.values.byteOffset, Type, s.count, components);
      for (let k = 0; k < s.count; ++k) {
        if (idx[k] >= a.count) fail(`${what}: accessor ${i}: sparse index ${idx[k]} >= count ${a.count}`);
        for (let c = 0; c < components; ++c) data[idx[k] * components + c] = val[k * components + c];
      }
    }
    return { data, count: a.count, components };
  };

  const prim = json.meshes?.[0]?.primitives?.[0];
  if (!prim) fail('no mesh primitive');
  if ((prim.mode ?? 4) !== 4) fail(`primitive mode ${prim.mode} (triangles expected)`);
  if (prim.attributes?.POSITION === undefined) fail('mesh without POSITION');
  const pos = accessor(prim.attributes.POSITION, 'POSITION');
  if (pos.components !== 3 || !(pos.data instanceof Float32Array)) fail('POSITION is not float VEC3');
  const n = pos.count;
  let normals = null;
  if (prim.attributes.NORMAL !== undefined) {
    const nrm = accessor(prim.attributes.NORMAL, 'NORMAL');
    if (nrm.count !== n || nrm.components !== 3 || !(nrm.data instanceof Float32Array)) fail('NORMAL is not float VEC3 per vertex');
    normals = nrm.data;
  }
  let indices;
  if (prim.indices !== undefined) {
    const ix = accessor(prim.indices, 'indices');
    if (ix.components !== 1 || ix.data instanceof Float32Array) fail('indices are not integers');
    indices = ix.data instanceof Uint8Array ? Uint16Array.from(ix.data) : ix.data;
    for (let k = 0; k < indices.length; ++k) if (indices[k] >= n) fail(`index ${indices[k]} >= vertex count ${n}`);
  } else {
    indices = new Uint32Array(n);
    for (let k = 0; k < n; ++k) indices[k] = k;
  }
  const targets = (prim.targets || []).map((t, k) => {
    if (t.POSITION === undefined) return new Float32Array(3 * n);
    const d = accessor(t.POSITION, `target ${k} POSITION`);
    if (d.count !== n || d.components !== 3 || !(d.data instanceof Float32Array)) fail(`target ${k}: POSITION is not float VEC3 per vertex`);
    return d.data;
  });
  const nodeIndex = (json.nodes || []).findIndex((nd) => nd.mesh === 0);
  const node = nodeIndex >= 0 ? json.nodes[nodeIndex] : {};
  return { json, positions: pos.data, normals, indices, targets, count: n, node };
}

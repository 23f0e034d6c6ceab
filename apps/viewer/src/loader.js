// The start of the page's load, inlined into index.html's head by build.mjs (src/inline.js) so
// that it runs while the viewer.js bundle still downloads: viewer.json, the .glb and rig.json are
// fetched in a worker, whose thread drains the 4-7 MB body while the page's main thread runs the
// bundle and creates the WebGL context. (A fetch() or preload on the main thread only reads its
// body between the main thread's tasks: it waited for the bundle, then took 300-400 ms of it.) The
// result, the .glb's bytes transferred (not copied), is window.superposeFiles, a promise of
// {manifest, glb, glbUrl, rigJson, rigUrl, arrived}. main.js imports fetchFiles() for a page
// without the inline loader.

// Fetches the manifest (viewer.json, or ?manifest=) and, at the same time, the .glb and rig.json
// under their default names, then follows the manifest's names when they differ. Self-contained
// (it runs as the worker's source): only globals, no imports.
export async function fetchFiles(page) {
  const params = new URL(page).searchParams;
  const at = (name) => new URL(name, page).href;
  // When each file was in (ms since the epoch: the worker's clock has another origin than the page's).
  const arrived = {};
  const now = (what) => (arrived[what] = performance.timeOrigin + performance.now());
  const glbOf = (m) => params.get('glb') || m.glb || 'rig.glb';
  const rigOf = (m) => params.get('rig') || m.rig || 'rig.json';
  const getGlb = (name) =>
    fetch(at(name)).then((r) => {
      if (!r.ok) throw new Error(`${name}: HTTP ${r.status} (the rig .glb)`);
      return r.arrayBuffer();
    }).then((b) => {
      now('glb');
      return b;
    });
  const getJson = (name) =>
    fetch(at(name))
      .then((r) => (r.ok ? r.json() : null))
      .catch(() => null);
  const early = { glb: glbOf({}), rig: rigOf({}) };
  const earlyGlb = getGlb(early.glb), earlyRig = getJson(early.rig);
  earlyGlb.catch(() => {});
  const manifest = (await getJson(params.get('manifest') || 'viewer.json')) || {};
  now('manifest');
  const glbUrl = glbOf(manifest), rigUrl = rigOf(manifest);
  const [glb, rigJson] = await Promise.all([
    glbUrl === early.glb ? earlyGlb : getGlb(glbUrl),
    rigUrl === early.rig ? earlyRig : getJson(rigUrl),
  ]);
  return { manifest, glb, glbUrl, rigJson, rigUrl, arrived };
}

// window.superposeFiles: fetchFiles() in a worker (from a blob: its source is fetchFiles' own
// text and the page's address, so it starts fetching as soon as it runs), or on this thread when no
// worker can be made.
export function startLoad() {
  const page = location.href;
  const here = () => fetchFiles(page);
  let files;
  try {
    const source = `const fetchFiles = ${fetchFiles};
fetchFiles(${JSON.stringify(page)}).then((r) => postMessage(r, [r.glb]), (err) => postMessage({ error: String((err && err.message) || err) }));`;
    const worker = new Worker(URL.createObjectURL(new Blob([source], { type: 'text/javascript' })));
    files = new Promise((resolve, reject) => {
      worker.onmessage = (e) => (e.data.error ? reject(new Error(e.data.error)) : resolve(e.data));
      worker.onerror = (e) => {
        e.preventDefault();
        resolve(here());  // the worker did not start (a policy refusing blob: workers): fetch here
      };
    });
  } catch {
    files = here();
  }
  files.catch(() => {});  // main.js reports it
  window.superposeFiles = files;
}

// Builds the viewer into dist/ (index.html, viewer.css, viewer.js: three.js bundled, no CDN).
// `npm run build`; scripts/setup.sh runs it; CMake copies dist/ next to the superpose binary.
// `node build.mjs --outdir DIR` builds into DIR instead (a page to try without touching dist/).
import { build } from 'esbuild';
import { copyFileSync, mkdirSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const at = process.argv.indexOf('--outdir');
const dist = at > 0 && process.argv[at + 1] ? process.argv[at + 1] : join(here, 'dist');
mkdirSync(dist, { recursive: true });
await build({
  entryPoints: [join(here, 'src/main.js')],
  bundle: true,
  minify: true,
  format: 'iife',
  target: 'es2020',
  outfile: join(dist, 'viewer.js'),
  legalComments: 'linked',
  logLevel: 'warning',
});
for (const f of ['index.html', 'viewer.css']) copyFileSync(join(here, 'src', f), join(dist, f));
console.log(`viewer: built ${dist}`);

// Builds the viewer into dist/ (index.html, viewer.css, viewer.js: three.js bundled, no CDN).
// `npm run build`; scripts/setup.sh runs it; CMake copies dist/ next to the superpose binary.
// `node build.mjs --outdir DIR` builds into DIR instead (a page to try without touching dist/).
// index.html gets the loader (src/inline.js, src/loader.js) inline in its head, in place of the
// `<!-- superpose:loader -->` line: it starts the fetches before viewer.js has arrived.
import { build } from 'esbuild';
import { copyFileSync, mkdirSync, readFileSync, writeFileSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const at = process.argv.indexOf('--outdir');
const dist = at > 0 && process.argv[at + 1] ? process.argv[at + 1] : join(here, 'dist');
mkdirSync(dist, { recursive: true });
const common = { bundle: true, minify: true, format: 'iife', target: 'es2020', logLevel: 'warning' };
await build({
  ...common,
  entryPoints: [join(here, 'src/main.js')],
  outfile: join(dist, 'viewer.js'),
  legalComments: 'linked',
});
const inline = await build({ ...common, entryPoints: [join(here, 'src/inline.js')], write: false, legalComments: 'none' });
const loader = inline.outputFiles[0].text.trim();
if (loader.includes('</script')) throw new Error('inline loader contains </script');
const marker = '<!-- superpose:loader -->';
const html = readFileSync(join(here, 'src/index.html'), 'utf8');
if (!html.includes(marker)) throw new Error(`src/index.html: no ${marker} line`);
writeFileSync(join(dist, 'index.html'), html.replace(marker, `<script>${loader}</script>`));
copyFileSync(join(here, 'src/viewer.css'), join(dist, 'viewer.css'));
console.log(`viewer: built ${dist}`);

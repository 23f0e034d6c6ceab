// Runs the Khronos glTF Validator on one .glb/.gltf and prints its report as JSON on stdout.
// usage: node tests/io/validate_gltf.mjs FILE
// Exit status: 0 when the report has no errors and no warnings, 1 otherwise, 2 on a usage or
// loading problem (e.g. the validator is not installed: run `npm ci` in tests/tools).
import { createRequire } from 'module';
import { readFileSync } from 'fs';
import { fileURLToPath } from 'url';
import path from 'path';

const here = path.dirname(fileURLToPath(import.meta.url));
const require = createRequire(path.join(here, '..', 'tools', 'package.json'));

if (process.argv.length !== 3) {
  console.error('usage: node validate_gltf.mjs FILE');
  process.exit(2);
}
let validator;
try {
  validator = require('gltf-validator');
} catch (e) {
  console.error('gltf-validator is not installed: run `npm ci` in tests/tools (' + e.message + ')');
  process.exit(2);
}
const file = process.argv[2];
const data = new Uint8Array(readFileSync(file));
const report = await validator.validateBytes(data, {
  uri: path.basename(file),
  maxIssues: 0,  // no limit
  externalResourceFunction: () => Promise.reject(new Error('external resources are not allowed')),
});
console.log(JSON.stringify(report, null, 1));
const n = report.issues;
process.exit(n.numErrors === 0 && n.numWarnings === 0 ? 0 : 1);

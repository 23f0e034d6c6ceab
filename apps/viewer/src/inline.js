// The inline part of index.html (build.mjs puts this, bundled and minified, in a <script> in the
// head): the fetches start before viewer.js has arrived.
import { startLoad } from './loader.js';

startLoad();

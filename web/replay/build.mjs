// Bundles the viewer (src/main.js + three.js) into one minified script that pkm embeds in
// every replay.html: crates/pkm-sim/assets/replay.min.js, with three.js's LICENSE beside it.
// Run `npm ci && npm run build` in this directory after changing the viewer (docs/replay.md).

import { build } from 'esbuild';
import { copyFileSync, readFileSync, statSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const assets = join(here, '..', '..', 'crates', 'pkm-sim', 'assets');
const out = join(assets, 'replay.min.js');

await build({
  entryPoints: [join(here, 'src', 'main.js')],
  bundle: true,
  minify: true,
  format: 'iife',
  target: ['es2020'],
  loader: { '.css': 'text' },
  legalComments: 'eof',
  charset: 'utf8',
  outfile: out,
  logLevel: 'info',
});
copyFileSync(join(here, 'node_modules', 'three', 'LICENSE'), join(assets, 'three.LICENSE'));

const js = readFileSync(out, 'utf8');
if (/<\/script/i.test(js) || js.includes('<!--')) {
  throw new Error('the bundle contains </script or <!--, which would end the page\'s script element');
}
const three = JSON.parse(readFileSync(join(here, 'node_modules', 'three', 'package.json'), 'utf8')).version;
console.log(`replay.min.js: ${statSync(out).size} bytes, three.js ${three}`);

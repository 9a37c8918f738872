// Bundles the viewer (src/main.js + three.js) into one minified script that pkm embeds in
// every replay.html: crates/pkm-sim/assets/replay.min.js, and the live page (src/live.js, the
// same robot drawing) into crates/pkm-sim/assets/live.min.js, the page the live server serves;
// three.js's LICENSE beside each. Run `npm ci && npm run build` in this directory after
// changing either (docs/replay.md, docs/live.md).

import { build } from 'esbuild';
import { copyFileSync, readFileSync, statSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const three = JSON.parse(readFileSync(join(here, 'node_modules', 'three', 'package.json'), 'utf8')).version;

async function bundle(entry, crate, name) {
  const assets = join(here, '..', '..', 'crates', crate, 'assets');
  const out = join(assets, name);
  await build({
    entryPoints: [join(here, 'src', entry)],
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
  console.log(`${name}: ${statSync(out).size} bytes, three.js ${three}`);
}

await bundle('main.js', 'pkm-sim', 'replay.min.js');
await bundle('live.js', 'pkm-sim', 'live.min.js');

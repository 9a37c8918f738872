// Entry point of the replay viewer: reads the header and the data embedded in the page, then
// builds the viewer. Failures are shown in the page and reported on the document as
// `data-replay-error` (the headless browser test reads it).

import css from './style.css';
import { decodeReplay } from './data.js';
import { Viewer, parseHash } from './viewer.js';

function fail(root, message) {
  document.documentElement.dataset.replayError = message;
  root.textContent = '';
  const p = document.createElement('p');
  p.className = 'pkm-error';
  p.textContent = `This replay cannot be shown: ${message}`;
  root.append(p);
}

async function start() {
  const root = document.getElementById('pkm-replay');
  const style = document.createElement('style');
  style.textContent = css;
  document.head.append(style);
  try {
    const header = JSON.parse(document.getElementById('pkm-replay-header').textContent);
    document.title = `${header.title} — pkm replay`;
    const data = await decodeReplay(header, document.getElementById('pkm-replay-data').textContent);
    window.pkmReplay = new Viewer(root, header, data, parseHash(location.hash));
  } catch (e) {
    console.error(e);
    fail(root, String((e && e.message) || e));
  }
}

start();

// umbrad's web view: builds one panel per camera from /api/status, reloads
// the frame and map images about once a second, and follows the events by
// Server-Sent Events (/api/events/stream). Read only; no external resources.
'use strict';

const cameras = {};  // name -> {root, frame, diff, overlay, status, open: Map(id -> event), plot}
const maxListed = 500;

function el(tag, cls, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text !== undefined) e.textContent = text;
  return e;
}

function camera(name) {
  if (cameras[name]) return cameras[name];
  const root = el('section', 'camera');
  root.dataset.camera = name;
  const title = el('h2', null, name);
  const state = el('span', 'state', '');
  title.appendChild(state);
  const panels = el('div', 'panels');
  const frame = el('img', 'frame');
  frame.alt = 'camera ' + name;
  const wrap = el('div', 'map-wrap');
  const diff = el('img', 'diff');
  diff.alt = 'differential map ' + name;
  const overlay = el('div', 'overlay');
  wrap.append(diff, overlay);
  panels.append(frame, wrap);
  const status = el('div', 'status', '');
  root.append(title, panels, status);
  document.getElementById('cameras').appendChild(root);
  const c = {root, state, frame, diff, overlay, status, open: new Map(), plot: null};
  cameras[name] = c;
  reloadImage(frame, '/api/cameras/' + encodeURIComponent(name) + '/frame.png');
  reloadImage(diff, '/api/cameras/' + encodeURIComponent(name) + '/diff.png', () => drawOverlay(c));
  return c;
}

// Reloads an image about once a second, the next request only after the last one finished.
function reloadImage(img, url, onload) {
  const next = () => setTimeout(() => { img.src = url + '?t=' + Date.now(); }, 1000);
  img.addEventListener('load', () => { if (onload) onload(); next(); });
  img.addEventListener('error', next);
  img.src = url + '?t=' + Date.now();
}

function fmt(v, digits) { return v === null || v === undefined ? '-' : Number(v).toFixed(digits); }

function drawOverlay(c) {
  c.overlay.replaceChildren();
  if (!c.plot || !c.diff.naturalWidth) return;
  const k = c.diff.clientWidth / c.diff.naturalWidth;
  for (const [id, e] of c.open) {
    const m = el('div', 'marker ' + (e.sign || ''));
    const x = c.plot.x + (((e.azimuth_deg % 360) + 360) % 360) / 360 * c.plot.w;
    const y = c.plot.y + (90 - e.elevation_deg) / 180 * c.plot.h;
    const r = Math.max(6, (e.extent_deg || 0) / 360 * c.plot.w);
    m.style.left = (x * k) + 'px';
    m.style.top = (y * k) + 'px';
    m.style.width = m.style.height = (2 * r * k) + 'px';
    m.appendChild(el('span', null, '#' + id));
    c.overlay.appendChild(m);
  }
}

async function refreshStatus() {
  try {
    const r = await fetch('/api/status', {cache: 'no-store'});
    const s = await r.json();
    for (const st of s.cameras) {
      if (!st.camera) continue;
      const c = camera(st.camera);
      c.plot = st.map_plot || c.plot;
      c.state.textContent = st.state || '';
      c.status.textContent = 'fps ' + fmt(st.fps, 1) + '  noise ' + fmt(st.noise_sigma, 4) +
          '  latency ' + fmt(st.latency_ms, 0) + ' ms (filter ' + fmt(st.filter_latency_s, 2) + ' s)' +
          '  solved ' + (st.frames_solved ?? '-') + '  last frame ' + (st.last_frame_time || '-');
      if (Array.isArray(st.open_events)) {
        c.open = new Map(st.open_events.map(e => [e.id, e]));
        drawOverlay(c);
      }
    }
  } catch (err) {
    // the daemon restarting: the next poll tries again
  }
  setTimeout(refreshStatus, 1000);
}

function listEvent(e, seq, live) {
  const list = document.getElementById('events');
  const li = el('li', (live ? 'live ' : 'history ') + (e.sign || ''));
  li.dataset.seq = seq;
  let text = (e.time || '') + ' ' + (e.camera || '') + ' ' + e.type;
  if (e.azimuth_deg !== undefined) text += ' az ' + fmt(e.azimuth_deg, 0) + ' el ' + fmt(e.elevation_deg, 0);
  if (e.sign) text += ' ' + e.sign;
  if (e.message) text += ' - ' + e.message;
  li.textContent = text;
  list.prepend(li);
  while (list.children.length > maxListed) list.lastChild.remove();
}

function applyEvent(e) {
  const c = e.camera ? cameras[e.camera] : null;
  if (!c || e.id === undefined) return;
  if (e.type === 'end') c.open.delete(e.id);
  else if (e.type === 'start' || e.type === 'update') c.open.set(e.id, e);
  drawOverlay(c);
}

async function follow() {
  let since = 0;
  try {
    const r = await fetch('/api/events?since=0', {cache: 'no-store'});
    const s = await r.json();
    for (const x of s.events) listEvent(x.event, x.seq, false);
    since = s.next;
  } catch (err) {
  }
  const source = new EventSource('/api/events/stream?since=' + since);
  const conn = document.getElementById('connection');
  source.onopen = () => { conn.textContent = 'live'; conn.className = 'connection up'; };
  source.onerror = () => { conn.textContent = 'reconnecting'; conn.className = 'connection down'; };
  source.onmessage = (m) => {
    let e;
    try { e = JSON.parse(m.data); } catch (err) { return; }
    listEvent(e, m.lastEventId, true);
    applyEvent(e);
  };
}

refreshStatus();
follow();

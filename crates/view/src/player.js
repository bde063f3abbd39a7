// motionlake's take player. Reads the JSON in #ml-data (crates/view/src/lib.rs, PlayerData) and
// builds the page inside #ml-player. No dependencies, no network. Tests and scripts read its
// state through window.motionlakePlayer; everything a person does goes through DOM events.
(() => {
  'use strict';
  const root = document.getElementById('ml-player');
  const dataNode = document.getElementById('ml-data');
  if (!root || !dataNode) return;
  const data = JSON.parse(dataNode.textContent);
  const UNLABELLED = '#808080';
  const SIDE_JOINT = ['#333333', '#0072b2', '#d55e00'];
  const SIDE_BONE = ['#777777', '#5fa8d3', '#f0a070'];
  const FOV = 45 * Math.PI / 180;
  const GUTTER = 180, RULER = 16, STRIP = 18, GAP = 3;
  const STAGE_W = 640, STAGE_H = 400;

  const el = (tag, attrs, ...kids) => {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === 'class') e.className = v; else if (k === 'text') e.textContent = v; else if (k.startsWith('on')) e.addEventListener(k.slice(2), v); else e.setAttribute(k, v);
    }
    for (const kid of kids) e.append(kid);
    return e;
  };
  const colourOf = (primitive) => {
    const c = data.class_of[primitive];
    return c === undefined || c < 0 || !data.legend[c] ? UNLABELLED : data.legend[c][1];
  };
  const rate = (fps) => String(Number(fps.toFixed(2)));
  const fmt = (x, d) => (x === null || x === undefined ? '–' : Number(x).toFixed(d));

  // ---- state -------------------------------------------------------------------------------
  const state = {
    take: -1, t: 0, playing: false, speed: 1, loop: null, loopOn: true, last: 0, timer: 0,
    cam: { yaw: 0.7, pitch: 0.3, dist: 0, follow: true },
    view: [0, 1], active: null, selected: null, drag: null, orbit: null, listRow: -1,
  };
  const takes = data.takes;
  for (const t of takes) {
    t.corr = { base: t.strips.length ? 0 : -1, segs: null, touched: false };
    resetCorrections(t);
  }

  function resetCorrections(t) {
    const base = t.strips[t.corr.base];
    t.corr.segs = base && base.segments.length ? base.segments.map((s) => ({ s: s[0], e: s[1], p: s[2] })) : [{ s: 0, e: t.frames, p: 'none' }];
    t.corr.touched = false;
  }
  const take = () => takes[state.take];
  const frame = () => Math.max(0, Math.min(take().frames - 1, Math.floor(state.t)));
  const packedFrame = (f) => Math.min(take().packed - 1, Math.floor(f / take().step));

  // ---- DOM ---------------------------------------------------------------------------------
  const takeSelect = el('select', { 'aria-label': 'take', onchange: () => { showTake(Number(takeSelect.value)); takeSelect.blur(); } });
  takes.forEach((t, i) => takeSelect.append(el('option', { value: String(i), text: `${t.path}${t.clip ? ' ' + t.clip : ''} (${t.frames} frames, ${rate(t.fps)} fps)` })));
  const info = el('div', { class: 'mlp-info' });
  const stage = el('canvas', { class: 'mlp-stage', width: String(STAGE_W), height: String(STAGE_H) });
  const side = el('div', { class: 'mlp-side' });
  const timeText = el('span', { class: 'mlp-time' });
  const playButton = el('button', { title: 'play / pause (space)', onclick: () => togglePlay() }, '▶ play');
  const speedSelect = el('select', { 'aria-label': 'speed', title: 'playback speed', onchange: () => { state.speed = Number(speedSelect.value); } });
  for (const s of [0.1, 0.25, 0.5, 1, 2, 4]) speedSelect.append(el('option', { value: String(s), text: `${s}×` }));
  speedSelect.value = '1';
  const loopBox = el('input', { type: 'checkbox', onchange: () => { state.loopOn = loopBox.checked; } });
  loopBox.checked = true;
  const followBox = el('input', { type: 'checkbox', onchange: () => { state.cam.follow = followBox.checked; draw(); } });
  followBox.checked = true;
  const timeline = el('canvas', { class: 'mlp-timeline', height: '100' });
  const legend = el('div', { class: 'mlp-legend' });
  const tip = el('div', { class: 'mlp-tip' });
  tip.hidden = true;
  const baseSelect = el('select', { 'aria-label': 'corrections start from', onchange: () => { const t = take(); t.corr.base = Number(baseSelect.value); resetCorrections(t); state.selected = null; updateEditBar(); draw(); } });
  const relabel = el('select', { 'aria-label': 'relabel', title: 'relabel the segment being corrected', onchange: () => { if (relabel.value) relabelSegment(relabel.value); relabel.value = ''; } });
  relabel.append(el('option', { value: '', text: 'relabel as…' }));
  for (const p of data.primitives) relabel.append(el('option', { value: p, text: p }));
  const annotator = el('input', { type: 'text', value: 'reviewer', size: '10', 'aria-label': 'annotator', title: 'written to the annotator column' });
  const downloadButton = el('button', { onclick: () => downloadCorrections() }, 'Download corrections');
  const status = el('span', { class: 'mlp-status' });

  root.append(
    data.title ? el('h1', { text: data.title }) : '',
    el('div', { class: 'mlp-bar' }, 'Take ', takeSelect),
    info,
    el('div', { class: 'mlp-main' }, stage, side),
    el('div', { class: 'mlp-controls' },
      el('button', { title: 'previous segment ([)', onclick: () => jumpSegment(-1) }, '◀◀'),
      el('button', { title: 'one frame back (←)', onclick: () => step(-1) }, '◀'),
      playButton,
      el('button', { title: 'one frame on (→)', onclick: () => step(1) }, '▶'),
      el('button', { title: 'next segment (])', onclick: () => jumpSegment(1) }, '▶▶'),
      speedSelect,
      el('label', { title: 'a played segment starts again at its end' }, loopBox, ' loop segment'),
      el('label', { title: 'the camera follows the root' }, followBox, ' follow'),
      el('button', { title: 'show the whole take in the timeline', onclick: () => { state.view = [0, take().frames]; draw(); } }, 'fit'),
      timeText),
    timeline,
    legend,
    el('div', { class: 'mlp-edit' },
      'Corrections from', baseSelect,
      el('button', { title: 'split the segment at the playhead (S)', onclick: () => splitSegment() }, 'split'),
      el('button', { title: 'merge the segment with the next (M)', onclick: () => mergeSegment() }, 'merge'),
      relabel, 'annotator', annotator, downloadButton, status),
    el('div', { class: 'mlp-help', text: '' }),
    tip,
  );
  root.lastElementChild.previousElementSibling.innerHTML =
    'Drag the figure to orbit, wheel to zoom. Timeline: click to jump, double-click a segment to play it, wheel to zoom, shift+wheel to pan; ' +
    'on the <b>corrections</b> row drag a boundary, <kbd>S</kbd> split, <kbd>M</kbd> merge, relabel from the list. ' +
    'Keys: <kbd>space</kbd> play, <kbd>←</kbd>/<kbd>→</kbd> frame, <kbd>[</kbd>/<kbd>]</kbd> segment, <kbd>Enter</kbd> play the selected segment.';
  for (const [name, colour] of data.legend) legend.append(el('span', {}, el('i', { style: `background:${colour}` }), name));
  legend.append(el('span', {}, el('i', { style: `background:${UNLABELLED}` }), 'unlabelled / not in the map'));

  if (data.selection.length) {
    const table = el('table', {}, el('tr', {}, ...['#', 'take', 'primitive', 'frames', 'confidence'].map((h) => el('th', { text: h }))));
    data.selection.forEach((r, i) => {
      const t = takes[r.take];
      const row = el('tr', { class: 'pick', 'data-row': String(i), title: `${t.path} ${t.clip}\n${r.source || ''}`, onclick: () => playListed(i) },
        el('td', { class: 'n', text: String(i + 1) }), el('td', { text: shortPath(t) }), el('td', { text: r.primitive || '' }),
        el('td', { class: 'n', text: `${r.start}–${r.end}` }), el('td', { class: 'n', text: fmt(r.confidence, 2) }));
      table.append(row);
    });
    side.append(el('div', { text: `${data.selection.length} segments from the query; click one to play it.` }), table);
  }
  // Without a query, the side lists the take's segments of the last strip clicked (at first the
  // last model's, else the first strip's); a click plays one.
  const takeList = el('div');
  if (!data.selection.length) side.append(takeList);
  function listTakeSegments() {
    if (data.selection.length) return;
    const t = take();
    const r = state.active && state.active.kind === 'strip' ? state.active.strip : t.strips.map((s) => s.table).lastIndexOf('segments');
    const k = r >= 0 ? r : 0;
    takeList.textContent = '';
    if (!t.strips[k]) { takeList.append(el('div', { class: 'mlp-help', text: 'This take has no label source or model segments yet.' })); return; }
    const strip = t.strips[k];
    const table = el('table', {}, el('tr', {}, ...['primitive', 'frames', 'seconds', 'conf.'].map((h) => el('th', { text: h }))));
    strip.segments.forEach((g) => {
      table.append(el('tr', { class: 'pick', title: 'play this segment', onclick: () => playSegment(g[0], g[1]) },
        el('td', { text: g[2] }), el('td', { class: 'n', text: `${g[0]}–${g[1]}` }),
        el('td', { class: 'n', text: `${(g[0] / t.fps).toFixed(2)}–${(g[1] / t.fps).toFixed(2)}` }), el('td', { class: 'n', text: fmt(g[3], 2) })));
    });
    takeList.append(el('div', { text: `${strip.name}: ${strip.segments.length} segments; click one to play it.` }), table);
  }
  function shortPath(t) {
    const parts = t.path.split('/');
    return parts.slice(-2).join('/') + (t.clip ? ' ' + t.clip : '');
  }

  // ---- positions ---------------------------------------------------------------------------
  async function unpack(t) {
    if (t.pos) return;
    const bin = atob(t.positions);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream('gzip'));
    const raw = new Uint16Array(await new Response(stream).arrayBuffer());
    const j3 = t.joints.length * 3, n = t.packed;
    const pos = new Float32Array(n * j3);
    for (let c = 0; c < j3; c++) {
      let q = 0;
      const o = t.origin[c % 3];
      for (let v = 0; v < n; v++) {
        q = (q + raw[c * n + v]) & 0xffff;
        pos[v * j3 + c] = o + t.quantum * q;
      }
    }
    t.pos = pos;
    // The figure's size: the largest extent of one frame, over up to 200 frames.
    let size = 0;
    for (let v = 0; v < n; v += Math.max(1, Math.floor(n / 200))) {
      const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
      for (let c = 0; c < j3; c++) { const x = pos[v * j3 + c]; lo[c % 3] = Math.min(lo[c % 3], x); hi[c % 3] = Math.max(hi[c % 3], x); }
      size = Math.max(size, hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
    }
    t.size = size > 0 ? size : 1;
    let ylo = Infinity, yhi = -Infinity;
    for (let i = 1; i < pos.length; i += 3) { ylo = Math.min(ylo, pos[i]); yhi = Math.max(yhi, pos[i]); }
    t.ground = ylo;
    t.middle = (ylo + yhi) / 2;
    if (image(t) === null && t.image) {
      t.img = new Image();
      t.img.onload = () => draw();
      t.img.src = t.image;
    }
  }
  const image = (t) => (t.img ? t.img : null);
  const joint = (t, v, j) => { const k = (v * t.joints.length + j) * 3; return [t.pos[k], t.pos[k + 1], t.pos[k + 2]]; };

  // ---- camera ------------------------------------------------------------------------------
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };

  function camera() {
    const t = take(), c = state.cam, v = packedFrame(frame());
    let target;
    if (c.follow) { const r = joint(t, v, 0); target = [r[0], t.middle, r[2]]; } else {
      target = [t.origin[0] + t.quantum * 32500, t.middle, t.origin[2] + t.quantum * 32500];
    }
    const cp = Math.cos(c.pitch);
    const eye = [target[0] + c.dist * cp * Math.sin(c.yaw), target[1] + c.dist * Math.sin(c.pitch), target[2] + c.dist * cp * Math.cos(c.yaw)];
    const fwd = norm(sub(target, eye));
    const right = norm(cross(fwd, [0, 1, 0]));
    const up = cross(right, fwd);
    return { eye, target, fwd, right, up, focal: (STAGE_H / 2) / Math.tan(FOV / 2), width: STAGE_W, height: STAGE_H, fov: FOV };
  }
  function project(cam, p) {
    const d = sub(p, cam.eye), z = dot(d, cam.fwd);
    if (z <= 1e-6) return null;
    return [cam.width / 2 + (dot(d, cam.right) / z) * cam.focal, cam.height / 2 - (dot(d, cam.up) / z) * cam.focal];
  }

  // ---- drawing -----------------------------------------------------------------------------
  function drawStage() {
    const g = stage.getContext('2d'), t = take(), cam = camera(), v = packedFrame(frame());
    g.fillStyle = '#f7f7f3';
    g.fillRect(0, 0, STAGE_W, STAGE_H);
    // Ground grid: a nice step near a quarter of the figure, 12 steps each way around the target.
    const raw = t.size / 4, mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const cell = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
    const cx = Math.round(cam.target[0] / cell) * cell, cz = Math.round(cam.target[2] / cell) * cell;
    g.strokeStyle = '#d8d8d0';
    g.lineWidth = 1;
    g.beginPath();
    for (let k = -12; k <= 12; k++) {
      for (const [a, b] of [[[cx + k * cell, t.ground, cz - 12 * cell], [cx + k * cell, t.ground, cz + 12 * cell]], [[cx - 12 * cell, t.ground, cz + k * cell], [cx + 12 * cell, t.ground, cz + k * cell]]]) {
        const pa = project(cam, a), pb = project(cam, b);
        if (pa && pb) { g.moveTo(pa[0], pa[1]); g.lineTo(pb[0], pb[1]); }
      }
    }
    g.stroke();
    const pts = t.joints.map((_, j) => project(cam, joint(t, v, j)));
    g.lineWidth = 2.5;
    g.lineCap = 'round';
    t.parents.forEach((p, j) => {
      if (p < 0 || !pts[j] || !pts[p]) return;
      g.strokeStyle = SIDE_BONE[t.sides[j]];
      g.beginPath(); g.moveTo(pts[p][0], pts[p][1]); g.lineTo(pts[j][0], pts[j][1]); g.stroke();
    });
    pts.forEach((q, j) => {
      if (!q) return;
      g.fillStyle = SIDE_JOINT[t.sides[j]];
      g.beginPath(); g.arc(q[0], q[1], 3.5, 0, 2 * Math.PI); g.fill();
    });
    g.fillStyle = '#555';
    g.font = '12px system-ui, sans-serif';
    g.fillText(`frame ${frame()}  ·  ${(frame() / t.fps).toFixed(3)} s`, 8, STAGE_H - 8);
  }

  // Timeline rows, top to bottom: ruler, motion image, one per strip, corrections.
  function rows() {
    const t = take(), out = [];
    let y = 0;
    out.push({ kind: 'ruler', name: 'frames', y0: y, y1: y + RULER }); y += RULER + GAP;
    if (t.image) { out.push({ kind: 'image', name: 'motion image', y0: y, y1: y + 76 }); y += 76 + GAP; }
    t.strips.forEach((s, i) => { out.push({ kind: 'strip', strip: i, name: s.name, y0: y, y1: y + STRIP }); y += STRIP + GAP; });
    out.push({ kind: 'corr', name: 'corrections', y0: y, y1: y + STRIP }); y += STRIP + GAP;
    return out;
  }
  const fx = (x) => state.view[0] + ((x - GUTTER) / (timeline.width - GUTTER)) * (state.view[1] - state.view[0]);
  const xf = (f) => GUTTER + ((f - state.view[0]) / (state.view[1] - state.view[0])) * (timeline.width - GUTTER);
  const rowSegments = (r) => (r.kind === 'corr' ? take().corr.segs : r.kind === 'strip' ? take().strips[r.strip].segments.map((s) => ({ s: s[0], e: s[1], p: s[2], c: s[3], m: s[4] })) : []);

  function drawTimeline() {
    const t = take(), rs = rows();
    const height = rs[rs.length - 1].y1 + 2;
    if (timeline.height !== height) timeline.height = height;
    const g = timeline.getContext('2d');
    g.clearRect(0, 0, timeline.width, timeline.height);
    g.font = '11px system-ui, sans-serif';
    g.textBaseline = 'middle';
    const w = timeline.width - GUTTER;
    for (const r of rs) {
      g.fillStyle = r.kind === 'corr' ? '#a33' : '#333';
      const label = r.kind === 'corr' ? `corrections${t.corr.touched ? ' (edited)' : ''}` : r.name;
      g.fillText(label.length > 30 ? label.slice(0, 29) + '…' : label, 4, (r.y0 + r.y1) / 2);
      if (r.kind === 'ruler') {
        const span = state.view[1] - state.view[0], raw = span / 8, mag = Math.pow(10, Math.floor(Math.log10(Math.max(raw, 1))));
        const tick = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
        g.fillStyle = '#777';
        for (let f = Math.ceil(state.view[0] / tick) * tick; f < state.view[1]; f += tick) {
          const x = xf(f);
          g.fillRect(x, r.y1 - 4, 1, 4);
          g.fillText(String(f), x + 2, r.y0 + 6);
        }
      } else if (r.kind === 'image') {
        const img = image(t);
        if (img && img.complete && img.naturalWidth) {
          g.imageSmoothingEnabled = false;
          const s = t.image_step, sx = state.view[0] / s, sw = (state.view[1] - state.view[0]) / s;
          g.drawImage(img, sx, 0, sw, img.naturalHeight, GUTTER, r.y0, w, r.y1 - r.y0);
        }
      } else {
        g.fillStyle = UNLABELLED;
        g.fillRect(GUTTER, r.y0, w, r.y1 - r.y0);
        rowSegments(r).forEach((seg, i) => {
          const x0 = Math.max(GUTTER, xf(seg.s)), x1 = Math.min(timeline.width, xf(seg.e));
          if (x1 <= x0) return;
          g.fillStyle = colourOf(seg.p);
          g.fillRect(x0, r.y0, x1 - x0, r.y1 - r.y0);
          if (x1 - x0 > 3) { g.fillStyle = '#ffffff'; g.fillRect(x0, r.y0, 1, r.y1 - r.y0); }
          const sel = state.selected;
          if (sel && sel.kind === r.kind && sel.strip === r.strip && sel.index === i) {
            g.strokeStyle = '#000'; g.lineWidth = 2; g.strokeRect(x0 + 1, r.y0 + 1, x1 - x0 - 2, r.y1 - r.y0 - 2);
          }
        });
      }
    }
    // Playhead: the middle of the current frame.
    const x = xf(frame() + 0.5);
    g.fillStyle = '#e00';
    if (x >= GUTTER && x <= timeline.width) g.fillRect(Math.round(x) - 1, 0, 2, timeline.height);
    if (state.loop) {
      g.fillStyle = 'rgba(255,0,0,0.12)';
      g.fillRect(xf(state.loop[0]), 0, xf(state.loop[1]) - xf(state.loop[0]), timeline.height);
    }
  }

  function draw() {
    if (state.take < 0 || !take().pos) return;
    drawStage();
    drawTimeline();
    const t = take(), f = frame();
    timeText.textContent = `${(f / t.fps).toFixed(3)} s / ${(t.frames / t.fps).toFixed(2)} s · frame ${f} / ${t.frames}`;
    playButton.textContent = state.playing ? '❚❚ pause' : '▶ play';
    playButton.classList.toggle('on', state.playing);
    side.querySelectorAll('tr.pick').forEach((tr) => tr.classList.toggle('current', Number(tr.dataset.row) === state.listRow));
  }

  // ---- playback ----------------------------------------------------------------------------
  // A timer, not requestAnimationFrame: it keeps time in background tabs and in headless
  // browsers, whose frames may come seldom; the canvas is redrawn on each tick.
  const TICK_MS = 15;
  function tick() {
    state.timer = 0;
    if (!state.playing) return;
    const now = performance.now();
    const dt = Math.min(0.25, Math.max(0, (now - state.last) / 1000));
    state.last = now;
    advance(dt * take().fps * state.speed);
    draw();
    if (state.playing) state.timer = setTimeout(tick, TICK_MS);
  }
  function advance(df) {
    const t = take();
    state.t += df;
    if (state.loop) {
      const [s, e] = state.loop;
      if (state.t >= e) {
        if (state.loopOn) state.t = s + ((state.t - s) % (e - s)); else { state.t = e - 1; stop(); }
      }
    } else if (state.t >= t.frames) { state.t = t.frames - 1; stop(); }
  }
  function play() {
    if (state.playing) return;
    if (!state.loop && frame() >= take().frames - 1) state.t = 0;
    state.playing = true;
    state.last = performance.now();
    if (!state.timer) state.timer = setTimeout(tick, TICK_MS);
    draw();
  }
  function stop() { state.playing = false; }
  function togglePlay() { if (state.playing) { stop(); draw(); } else play(); }
  function seek(f, keepLoop) {
    const t = take();
    state.t = Math.max(0, Math.min(t.frames - 1, Math.floor(f)));
    if (!keepLoop && state.loop && (state.t < state.loop[0] || state.t >= state.loop[1])) state.loop = null;
    // Keep the playhead in the visible window.
    const [v0, v1] = state.view;
    if (state.t < v0 || state.t >= v1) { const span = v1 - v0; state.view = [Math.max(0, Math.min(t.frames - span, state.t - span / 2)), 0]; state.view[1] = state.view[0] + span; }
    draw();
  }
  function step(n) { stop(); seek(frame() + n * take().step, true); }
  function playSegment(s, e) {
    state.loop = [s, e];
    state.t = s;
    const [v0, v1] = state.view;
    if (s < v0 || e > v1) { const span = Math.max(v1 - v0, (e - s) * 1.5); state.view = [Math.max(0, Math.min(take().frames - span, s - (span - (e - s)) / 2)), 0]; state.view[1] = Math.min(take().frames, state.view[0] + span); }
    state.playing = false;
    play();
  }
  function activeSegments() {
    const r = rows().find((x) => state.active && x.kind === state.active.kind && x.strip === state.active.strip) || rows().find((x) => x.kind === 'corr');
    return { row: r, segs: rowSegments(r) };
  }
  function jumpSegment(dir) {
    const { row, segs } = activeSegments(), f = frame();
    if (!segs.length) return;
    let i = segs.findIndex((s) => f >= s.s && f < s.e);
    if (i < 0) i = dir > 0 ? segs.findIndex((s) => s.s > f) - 1 : segs.findIndex((s) => s.s > f);
    if (i < -1) i = segs.length;
    const j = Math.max(0, Math.min(segs.length - 1, i + dir));
    state.selected = { kind: row.kind, strip: row.strip, index: j };
    stop();
    seek(segs[j].s);
  }

  // ---- corrections -------------------------------------------------------------------------
  function editIndex() {
    const t = take(), sel = state.selected;
    if (sel && sel.kind === 'corr' && t.corr.segs[sel.index]) return sel.index;
    const f = frame();
    return t.corr.segs.findIndex((s) => f >= s.s && f < s.e);
  }
  function touched(what) {
    take().corr.touched = true;
    status.textContent = what;
    updateEditBar();
    draw();
  }
  function splitSegment() {
    const t = take(), f = frame(), i = t.corr.segs.findIndex((s) => f > s.s && f < s.e);
    if (i < 0) { status.textContent = 'the playhead is on a boundary or outside every segment: nothing to split'; return; }
    const s = t.corr.segs[i];
    t.corr.segs.splice(i, 1, { s: s.s, e: f, p: s.p }, { s: f, e: s.e, p: s.p });
    state.selected = { kind: 'corr', index: i + 1 };
    touched(`split ${s.p} at frame ${f}`);
  }
  function mergeSegment() {
    const t = take(), i = editIndex();
    if (i < 0 || i + 1 >= t.corr.segs.length) { status.textContent = 'no next segment to merge with'; return; }
    const a = t.corr.segs[i], b = t.corr.segs[i + 1];
    t.corr.segs.splice(i, 2, { s: a.s, e: b.e, p: a.p });
    state.selected = { kind: 'corr', index: i };
    touched(`merged frames ${a.s}–${b.e} as ${a.p}`);
  }
  function relabelSegment(p) {
    const t = take(), i = editIndex();
    if (i < 0) { status.textContent = 'select a segment of the corrections row first'; return; }
    const s = t.corr.segs[i];
    const was = s.p;
    s.p = p;
    state.selected = { kind: 'corr', index: i };
    touched(`frames ${s.s}–${s.e}: ${was} → ${p}`);
  }
  function csvField(v) {
    const s = String(v);
    return /[",\n\r]/.test(s) ? '"' + s.replace(/"/g, '""') + '"' : s;
  }
  function correctionsCsv() {
    const lines = ['sequence_id,primitive,start_frame,end_frame,annotator'];
    for (const t of takes) {
      if (!t.corr.touched) continue;
      for (const s of t.corr.segs) lines.push([t.id, s.p, s.s, s.e, annotator.value].map(csvField).join(','));
    }
    return lines.join('\n') + '\n';
  }
  function reviewName() {
    const d = new Date(), two = (n) => String(n).padStart(2, '0');
    return `review-${d.getFullYear()}-${two(d.getMonth() + 1)}-${two(d.getDate())}.csv`;
  }
  function downloadCorrections() {
    const n = takes.filter((t) => t.corr.touched).length;
    if (!n) { status.textContent = 'nothing corrected yet'; return; }
    const a = el('a', { download: reviewName() });
    a.href = URL.createObjectURL(new Blob([correctionsCsv()], { type: 'text/csv' }));
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
    status.textContent = `${a.download}: ${n} take${n === 1 ? '' : 's'}; import with  motionlake labels import ${a.download} --lake LAKE  (source import:${a.download})`;
  }
  function updateEditBar() {
    const t = take();
    baseSelect.textContent = '';
    t.strips.forEach((s, i) => baseSelect.append(el('option', { value: String(i), text: s.name })));
    baseSelect.append(el('option', { value: '-1', text: 'nothing (one none segment)' }));
    baseSelect.value = String(t.corr.base);
    const n = takes.filter((x) => x.corr.touched).length;
    downloadButton.textContent = `Download corrections (${n} take${n === 1 ? '' : 's'})`;
  }

  // ---- timeline events ---------------------------------------------------------------------
  function hit(ev) {
    const b = timeline.getBoundingClientRect();
    const x = (ev.clientX - b.left) * (timeline.width / b.width), y = (ev.clientY - b.top) * (timeline.height / b.height);
    const row = rows().find((r) => y >= r.y0 && y < r.y1) || null;
    const f = fx(x);
    let index = -1, segs = [];
    if (row && (row.kind === 'strip' || row.kind === 'corr')) { segs = rowSegments(row); index = segs.findIndex((s) => f >= s.s && f < s.e); }
    return { x, y, f, row, index, segs };
  }
  function nearEdge(h) {
    if (!h.row || h.row.kind !== 'corr' || h.x < GUTTER) return null;
    const segs = take().corr.segs;
    let best = null;
    segs.forEach((s, i) => {
      for (const [edge, f] of [['s', s.s], ['e', s.e]]) {
        const d = Math.abs(xf(f) - h.x);
        if (d <= 5 && (!best || d < best.d)) best = { d, i, edge, f };
      }
    });
    if (!best) return null;
    // A boundary two segments share moves as one.
    const { i, edge } = best;
    const pair = edge === 'e' ? (segs[i + 1] && segs[i + 1].s === segs[i].e ? [i, i + 1] : [i, -1]) : (segs[i - 1] && segs[i - 1].e === segs[i].s ? [i - 1, i] : [-1, i]);
    return { left: pair[0], right: pair[1], from: best.f };
  }
  function dragTo(f) {
    const t = take(), segs = t.corr.segs, d = state.drag;
    const lo = d.left >= 0 ? segs[d.left].s + 1 : d.right > 0 ? segs[d.right - 1].e : 0;
    const hi = d.right >= 0 ? segs[d.right].e - 1 : d.left + 1 < segs.length ? segs[d.left + 1].s : t.frames;
    const b = Math.max(lo, Math.min(hi, Math.round(f)));
    if (d.left >= 0) segs[d.left].e = b;
    if (d.right >= 0) segs[d.right].s = b;
    d.to = b;
    draw();
  }
  timeline.addEventListener('pointerdown', (ev) => {
    if (state.take < 0 || ev.button !== 0) return;
    const h = hit(ev);
    if (!h.row || h.x < GUTTER) return;
    const edge = nearEdge(h);
    if (edge) {
      state.drag = { ...edge, to: edge.from };
      ev.preventDefault();
      return;
    }
    if (h.row.kind === 'strip' || h.row.kind === 'corr') {
      const changed = !state.active || state.active.strip !== h.row.strip;
      state.active = { kind: h.row.kind, strip: h.row.strip };
      if (changed && h.row.kind === 'strip') listTakeSegments();
      state.selected = h.index >= 0 ? { kind: h.row.kind, strip: h.row.strip, index: h.index } : null;
    }
    seek(h.f);
  });
  window.addEventListener('pointermove', (ev) => {
    if (state.drag) { dragTo(hit(ev).f); return; }
  });
  window.addEventListener('pointerup', () => {
    if (!state.drag) return;
    const d = state.drag;
    state.drag = null;
    if (d.to !== d.from) touched(`moved a boundary from frame ${d.from} to ${d.to}`);
  });
  timeline.addEventListener('dblclick', (ev) => {
    const h = hit(ev);
    if (h.index < 0) return;
    const s = h.segs[h.index];
    state.selected = { kind: h.row.kind, strip: h.row.strip, index: h.index };
    playSegment(s.s, s.e);
  });
  timeline.addEventListener('mousemove', (ev) => {
    if (state.take < 0 || state.drag) { tip.hidden = true; return; }
    const h = hit(ev);
    timeline.style.cursor = nearEdge(h) ? 'col-resize' : 'pointer';
    if (h.index < 0 || h.x < GUTTER) { tip.hidden = true; return; }
    const s = h.segs[h.index], fps = take().fps;
    tip.textContent = `${s.p}\nframes ${s.s}–${s.e} (${s.e - s.s})\n${(s.s / fps).toFixed(3)}–${(s.e / fps).toFixed(3)} s` +
      (s.c !== undefined ? `\nconfidence ${fmt(s.c, 3)}\nmin_confidence ${fmt(s.m, 3)}` : '') + `\n${h.row.kind === 'corr' ? 'corrections' : h.row.name}`;
    tip.style.left = `${ev.clientX + 14}px`;
    tip.style.top = `${ev.clientY + 14}px`;
    tip.hidden = false;
  });
  timeline.addEventListener('mouseleave', () => { tip.hidden = true; });
  timeline.addEventListener('wheel', (ev) => {
    ev.preventDefault();
    const t = take(), [v0, v1] = state.view, span = v1 - v0;
    if (ev.shiftKey || Math.abs(ev.deltaX) > Math.abs(ev.deltaY)) {
      const d = (ev.deltaX || ev.deltaY) > 0 ? span / 8 : -span / 8;
      const a = Math.max(0, Math.min(t.frames - span, v0 + d));
      state.view = [a, a + span];
    } else {
      const at = Math.max(v0, Math.min(v1, fx(hit(ev).x)));
      const next = Math.max(Math.min(20, t.frames), Math.min(t.frames, span * (ev.deltaY > 0 ? 1.25 : 0.8)));
      let a = at - ((at - v0) / span) * next;
      a = Math.max(0, Math.min(t.frames - next, a));
      state.view = [a, a + next];
    }
    draw();
  }, { passive: false });

  // ---- stage events (orbit, zoom) ----------------------------------------------------------
  stage.addEventListener('pointerdown', (ev) => { state.orbit = { x: ev.clientX, y: ev.clientY, yaw: state.cam.yaw, pitch: state.cam.pitch }; stage.style.cursor = 'grabbing'; });
  window.addEventListener('pointermove', (ev) => {
    const o = state.orbit;
    if (!o) return;
    state.cam.yaw = o.yaw - (ev.clientX - o.x) * 0.01;
    state.cam.pitch = Math.max(-1.4, Math.min(1.4, o.pitch + (ev.clientY - o.y) * 0.01));
    draw();
  });
  window.addEventListener('pointerup', () => { state.orbit = null; stage.style.cursor = ''; });
  stage.addEventListener('wheel', (ev) => { ev.preventDefault(); state.cam.dist *= ev.deltaY > 0 ? 1.15 : 1 / 1.15; draw(); }, { passive: false });

  // ---- keys --------------------------------------------------------------------------------
  document.addEventListener('keydown', (ev) => {
    const tag = ev.target && ev.target.tagName;
    if (state.take < 0 || tag === 'INPUT' || tag === 'SELECT' || tag === 'TEXTAREA' || ev.ctrlKey || ev.metaKey || ev.altKey) return;
    const k = ev.key;
    if (k === ' ') togglePlay();
    else if (k === 'ArrowLeft') step(ev.shiftKey ? -10 : -1);
    else if (k === 'ArrowRight') step(ev.shiftKey ? 10 : 1);
    else if (k === '[') jumpSegment(-1);
    else if (k === ']') jumpSegment(1);
    else if (k === 's' || k === 'S') splitSegment();
    else if (k === 'm' || k === 'M') mergeSegment();
    else if (k === 'Home') { stop(); seek(0); } else if (k === 'End') { stop(); seek(take().frames - 1); } else if (k === 'Enter') {
      const { segs } = activeSegments(), sel = state.selected;
      if (sel && segs[sel.index]) playSegment(segs[sel.index].s, segs[sel.index].e); else return;
    } else return;
    ev.preventDefault();
  });

  // ---- takes -------------------------------------------------------------------------------
  async function showTake(i) {
    if (i === state.take) return;
    stop();
    const t = takes[i];
    await unpack(t);
    state.take = i;
    state.t = 0;
    state.loop = null;
    state.selected = null;
    state.active = null;
    state.view = [0, t.frames];
    state.cam.dist = t.size * 2.6;
    takeSelect.value = String(i);
    info.textContent = `${t.path}${t.clip ? ' · ' + t.clip : ''} · ${t.frames} frames at ${rate(t.fps)} fps (${(t.frames / t.fps).toFixed(2)} s)` +
      ` · figure at ${(t.fps / t.step).toFixed(1)} fps · ${t.joints.length} joints · ${t.strips.length} strip${t.strips.length === 1 ? '' : 's'} · sequence ${t.id}`;
    updateEditBar();
    listTakeSegments();
    draw();
  }
  async function playListed(row) {
    const r = data.selection[row];
    state.listRow = row;
    await showTake(r.take);
    playSegment(r.start, r.end);
  }

  function fitTimeline() {
    // The root's width less its padding (8 px a side) and the canvas border.
    timeline.width = Math.max(600, Math.floor(root.clientWidth || 996) - 18);
    timeline.style.width = `${timeline.width}px`;
  }

  // ---- start -------------------------------------------------------------------------------
  const api = {
    data,
    state: () => ({ take: state.take < 0 ? null : take().id, takeIndex: state.take, frame: state.take < 0 ? 0 : frame(), playing: state.playing, loop: state.loop, view: state.view.slice(), selected: state.selected, listRow: state.listRow }),
    camera: () => { const c = camera(); return { eye: c.eye, target: c.target, width: c.width, height: c.height, fov: c.fov }; },
    projected: () => { const c = camera(), t = take(), v = packedFrame(frame()); return t.joints.map((_, j) => project(c, joint(t, v, j))); },
    rows: () => rows().map((r) => ({ kind: r.kind, name: r.name, y0: r.y0, y1: r.y1 })),
    timelineX: (f) => xf(f),
    corrections: () => take().corr.segs.map((s) => ({ ...s })),
    correctionsCsv,
    elements: { stage, timeline, playButton, downloadButton, relabel, loopBox, takeSelect, baseSelect },
  };
  api.ready = (async () => {
    if (!takes.length) { root.append(el('p', { text: 'No takes to show.' })); return; }
    if (typeof DecompressionStream === 'undefined') { root.append(el('p', { text: 'This browser cannot unpack the positions (no DecompressionStream): use a current Chrome, Firefox or Safari.' })); return; }
    fitTimeline();
    const hash = new URLSearchParams(location.hash.slice(1));
    let first = 0;
    if (hash.has('take')) { const h = hash.get('take'), k = takes.findIndex((t) => t.id === h); first = k >= 0 ? k : Math.max(0, Math.min(takes.length - 1, Number(h) || 0)); }
    await showTake(first);
    if (hash.has('yaw')) state.cam.yaw = Number(hash.get('yaw'));
    if (hash.has('pitch')) state.cam.pitch = Number(hash.get('pitch'));
    if (hash.has('frame')) seek(Number(hash.get('frame')));
    draw();
    root.dataset.ready = '1';
  })();
  window.motionlakePlayer = api;
})();

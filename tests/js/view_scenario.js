// Injected last into the page under test (tests/view_html.rs). The scenario named by the URL's
// `scenario=` drives the player with synthesized DOM events, the way a person would, and writes
// what it saw as JSON into the pre element #test-result, for Chromium's --dump-dom.
(async () => {
  const out = {};
  const hash = new URLSearchParams(location.hash.slice(1));
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  const P = window.motionlakePlayer;
  const key = (k, extra) => document.dispatchEvent(new KeyboardEvent('keydown', { key: k, bubbles: true, cancelable: true, ...extra }));
  const timeline = () => P.elements.timeline;
  const row = (kind, name) => P.rows().find((r) => r.kind === kind && (name === undefined || r.name === name));
  const at = (f, r) => { const b = timeline().getBoundingClientRect(); return { clientX: b.left + P.timelineX(f), clientY: b.top + (r.y0 + r.y1) / 2 }; };
  const pointer = (type, where, target) => (target || timeline()).dispatchEvent(new PointerEvent(type, { ...where, bubbles: true, cancelable: true, pointerId: 1, pointerType: 'mouse', button: 0, buttons: type === 'pointerup' ? 0 : 1, isPrimary: true }));
  const mouse = (type, where) => timeline().dispatchEvent(new MouseEvent(type, { ...where, bubbles: true, cancelable: true, button: 0 }));
  const change = (select, value) => { select.value = value; select.dispatchEvent(new Event('change', { bubbles: true })); };
  const snapshot = () => ({ state: P.state(), camera: P.camera(), projected: P.projected() });
  async function until(test, ms) { const end = performance.now() + ms; while (!test() && performance.now() < end) await sleep(20); return test(); }
  // Samples the frame every 15 ms while `ms` pass.
  async function watch(ms) { const seen = []; const end = performance.now() + ms; while (performance.now() < end) { seen.push(P.state().frame); await sleep(15); } return seen; }

  try {
    const started = performance.now();
    await P.ready;
    out.ready_ms = performance.now();
    out.load_ms = out.ready_ms - started;
    out.take = P.state().take;
    const t = P.data.takes[P.state().takeIndex];
    out.frames = t.frames; out.step = t.step; out.packed = t.packed; out.feet = t.feet;
    out.stage = (({ left, top, width, height }) => ({ left, top, width, height }))(P.elements.stage.getBoundingClientRect());
    out.shown = snapshot();
    const scenario = hash.get('scenario');

    if (scenario === 'interact') {
      // The page opened at the hash's frame.
      out.frame0 = snapshot();
      for (let i = 0; i < 5; i++) key('ArrowRight');
      out.stepped = snapshot();

      // Double-click a model segment of at least 12 frames: it plays from its start and, with
      // "loop segment" off, stops on its last frame.
      const strips = t.strips;
      const model = strips.findIndex((s) => s.table === 'segments');
      const seg = strips[model].segments.find((s) => s[1] - s[0] >= 12);
      out.segment = seg;
      const modelRow = row('strip', strips[model].name);
      P.elements.loopBox.click();
      mouse('dblclick', at((seg[0] + seg[1]) / 2, modelRow));
      out.play_start = P.state();
      out.once_seen = await watch(40);
      await until(() => !P.state().playing, 20000);
      out.play_end = P.state();
      // With it on, the segment plays again and again.
      P.elements.loopBox.click();
      mouse('dblclick', at((seg[0] + seg[1]) / 2, modelRow));
      out.loop_seen = await watch(Math.ceil(2.5 * 1000 * (seg[1] - seg[0]) / t.fps));
      out.loop_playing = P.state().playing;
      key(' ');
      out.after_space = P.state();

      // Corrections from the model's strip: zoom the timeline (wheel), drag a boundary 5 frames
      // to the right, relabel another segment, split a third, then download.
      change(P.elements.baseSelect, String(model));
      const corr = P.corrections();
      const i = corr.findIndex((s, k) => k + 3 < corr.length && corr[k + 1].s === s.e && corr[k + 1].e - corr[k + 1].s > 8 && corr[k + 2].e - corr[k + 2].s > 2 && corr[k + 3].e - corr[k + 3].s > 4);
      const boundary = corr[i].e;
      const corrRow = () => row('corr');
      for (let k = 0; k < 10; k++) timeline().dispatchEvent(new WheelEvent('wheel', { ...at(boundary, corrRow()), deltaY: -100, bubbles: true, cancelable: true }));
      out.zoomed_view = P.state().view;
      pointer('pointerdown', at(boundary, corrRow()));
      pointer('pointermove', at(boundary + 2.2, corrRow()));
      pointer('pointermove', at(boundary + 5, corrRow()));
      pointer('pointerup', at(boundary + 5, corrRow()));
      out.dragged = { index: i, from: boundary, corrections: P.corrections() };
      const target = P.corrections()[i + 2];
      const relabelTo = target.p === 'turn' ? 'reach' : 'turn';
      pointer('pointerdown', at((target.s + target.e) / 2, corrRow()));
      pointer('pointerup', at((target.s + target.e) / 2, corrRow()));
      change(P.elements.relabel, relabelTo);
      out.relabelled = { index: i + 2, to: relabelTo, from: target.p };
      const third = P.corrections()[i + 3];
      const splitAt = third.s + 2;
      pointer('pointerdown', at(splitAt + 0.5, corrRow()));
      pointer('pointerup', at(splitAt + 0.5, corrRow()));
      key('s');
      out.split = { at: splitAt, frame: P.state().frame, corrections: P.corrections() };
      let blob = null;
      const original = URL.createObjectURL;
      URL.createObjectURL = (b) => { blob = b; return original.call(URL, b); };
      P.elements.downloadButton.click();
      out.csv = blob ? await blob.text() : null;
      out.download_label = P.elements.downloadButton.textContent;
    } else if (scenario === 'list') {
      const rows = document.querySelectorAll('#ml-player tr.pick');
      out.listed = rows.length;
      const pick = Number(hash.get('row') || '0');
      rows[pick].dispatchEvent(new MouseEvent('click', { bubbles: true, cancelable: true }));
      await until(() => P.state().loop !== null, 5000);
      out.picked = P.data.selection[pick];
      out.after_click = P.state();
      out.picked_take = P.data.takes[P.data.selection[pick].take].id;
      out.seen = await watch(300);
    } else if (scenario === 'play') {
      key(' ');
      out.seen = await watch(2000);
      key(' ');
      out.stopped = P.state();
    }
  } catch (e) {
    out.exception = String((e && e.stack) || e);
  }
  out.errors = window.__mlErrors || ['the error hook did not run'];
  out.resources = performance.getEntriesByType('resource').map((r) => r.name);
  const pre = document.createElement('pre');
  pre.id = 'test-result';
  pre.textContent = JSON.stringify(out);
  document.body.append(pre);
})();

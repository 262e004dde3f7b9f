// OmniControl trajectory sketcher: runs as gr.HTML js_on_load (element, trigger, props, watch).
// Value contract (JSON string, see template.html): {version, length, fps, active, joints}.
// Every edit writes props.value and fires the custom 'sketch' event; Python re-validates it.
(() => {
  const sk = props.skeleton;            // {names: [...22], parents: [...], diagram: [[x, y], ...]}
  const $ = (sel) => element.querySelector(sel);
  const top = $('.sk-top'), curve = $('.sk-curve'), svg = $('.sk-body');
  const ctxTop = top.getContext('2d'), ctxCurve = curve.getContext('2d');
  const COLORS = ['#f97316', '#38bdf8', '#a3e635', '#f472b6', '#facc15', '#c084fc', '#2dd4bf', '#fb7185'];
  const Y_MIN = -0.1, Y_MAX = 2.4, HIT_PX = 9, LABEL_GAP_PX = 36;
  let state = {version: 1, length: 196, fps: 20, active: 'pelvis', joints: {}};
  let mode = 'draw', stroke = null, drag = null, selected = -1;
  let view = {scale: 55, ox: top.width / 2, oy: top.height - 95};

  // ------------------------------------------------------------------ state <-> value
  function load() {
    const previousLength = state.length;
    try {
      const v = JSON.parse(props.value || '{}');
      if (v && typeof v === 'object' && v.joints && typeof v.joints === 'object') {
        state = {version: 1, length: +v.length || 196, fps: +v.fps || 20,
                 active: sk.names.includes(v.active) ? v.active : state.active, joints: v.joints};
      }
    } catch (e) { console.warn('sketcher: ignoring bad value', e); }
    // A new motion length resets the drawing range to the whole motion (a 9.8 s preset must not
    // keep a 6 s range); the same length keeps a range the user narrowed.
    const last = state.length - 1, start = $('.sk-start'), end = $('.sk-end');
    start.max = end.max = last;
    if (state.length !== previousLength || !+end.value || +end.value > last) end.value = last;
    if (+start.value > +end.value) start.value = 0;
    selected = -1;
    renderAll();
  }
  function commit() {
    for (const k of Object.keys(state.joints)) if (!state.joints[k].length) delete state.joints[k];
    props.value = JSON.stringify(state);
    trigger('sketch');
    renderAll();
  }
  const pts = () => (state.joints[state.active] = state.joints[state.active] || []);
  const clampFrame = (f) => Math.max(0, Math.min(state.length - 1, Math.round(f)));
  const heightValue = () => ($('.sk-yfree').checked ? null : +(+$('.sk-height').value).toFixed(3));

  // ------------------------------------------------------------------ geometry
  const toScreen = (x, z) => [view.ox - x * view.scale, view.oy - z * view.scale];  // +x left, +z up
  const toWorld = (px, py) => [(view.ox - px) / view.scale, (view.oy - py) / view.scale];
  function canvasXY(canvas, ev) {
    const r = canvas.getBoundingClientRect();
    return [(ev.clientX - r.left) * canvas.width / r.width, (ev.clientY - r.top) * canvas.height / r.height];
  }
  const curveX = (f) => 30 + f / Math.max(1, state.length - 1) * (curve.width - 45);
  const curveY = (y) => curve.height - 18 - (y - Y_MIN) / (Y_MAX - Y_MIN) * (curve.height - 30);
  const curveFrame = (px) => clampFrame((px - 30) / (curve.width - 45) * (state.length - 1));
  const curveHeight = (py) => Y_MIN + (curve.height - 18 - py) / (curve.height - 30) * (Y_MAX - Y_MIN);

  function resample(points, n) {  // points [[x, z]...] -> n points evenly spaced by arc length
    const cum = [0];
    for (let i = 1; i < points.length; i++) cum.push(cum[i - 1] + Math.hypot(points[i][0] - points[i - 1][0], points[i][1] - points[i - 1][1]));
    const total = cum[cum.length - 1], out = [];
    for (let k = 0; k < n; k++) {
      const s = n === 1 ? total : total * k / (n - 1);
      let i = 1;
      while (i < cum.length - 1 && cum[i] < s) i++;
      const t = cum[i] === cum[i - 1] ? 0 : (s - cum[i - 1]) / (cum[i] - cum[i - 1]);
      const a = points[i - 1], b = points[Math.min(i, points.length - 1)];
      out.push([a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]);
    }
    return out;
  }
  function nearest(px, py, list, project) {
    let best = -1, bd = HIT_PX;
    list.forEach((p, i) => { const [sx, sy] = project(p); const d = Math.hypot(sx - px, sy - py); if (d < bd) { bd = d; best = i; } });
    return best;
  }
  const topProject = (p) => toScreen(p.x ?? 0, p.z ?? 0);
  const curveProject = (p) => [curveX(p.frame), curveY(p.y ?? Y_MIN)];

  // ------------------------------------------------------------------ drawing
  function jointColor(name) { return COLORS[Math.max(0, sk.names.indexOf(name)) % COLORS.length]; }
  function drawTop() {
    const c = ctxTop, W = top.width, H = top.height;
    c.clearRect(0, 0, W, H);
    c.fillStyle = '#0f172a'; c.fillRect(0, 0, W, H);
    c.lineWidth = 1;
    const [x0, z0] = toWorld(W, H), [x1, z1] = toWorld(0, 0);
    for (let x = Math.floor(x0); x <= Math.ceil(x1); x++) {
      c.strokeStyle = x === 0 ? '#475569' : '#1e293b';
      const [sx] = toScreen(x, 0); c.beginPath(); c.moveTo(sx, 0); c.lineTo(sx, H); c.stroke();
    }
    for (let z = Math.floor(z0); z <= Math.ceil(z1); z++) {
      c.strokeStyle = z === 0 ? '#475569' : '#1e293b';
      const [, sy] = toScreen(0, z); c.beginPath(); c.moveTo(0, sy); c.lineTo(W, sy); c.stroke();
    }
    // start position and facing (+z)
    const [ox, oy] = toScreen(0, 0);
    c.fillStyle = '#e2e8f0'; c.beginPath(); c.arc(ox, oy, 6, 0, 2 * Math.PI); c.fill();
    c.strokeStyle = '#e2e8f0'; c.lineWidth = 2; c.beginPath(); c.moveTo(ox, oy); c.lineTo(ox, oy - 40); c.stroke();
    c.beginPath(); c.moveTo(ox - 6, oy - 32); c.lineTo(ox, oy - 42); c.lineTo(ox + 6, oy - 32); c.stroke();
    c.font = '11px sans-serif'; c.fillText('start · facing', ox + 9, oy + 4);
    let labels = 0;
    for (const [name, list] of Object.entries(state.joints)) {
      const active = name === state.active, col = jointColor(name);
      let lastLabel = null;
      const xz = list.filter((p) => p.x != null || p.z != null);
      c.globalAlpha = active ? 1 : 0.45;
      c.strokeStyle = col; c.lineWidth = active ? 2 : 1.5;
      c.beginPath(); xz.forEach((p, i) => { const [sx, sy] = topProject(p); i ? c.lineTo(sx, sy) : c.moveTo(sx, sy); }); c.stroke();
      list.forEach((p, i) => {
        const [sx, sy] = topProject(p);
        c.fillStyle = (active && i === selected) ? '#ffffff' : col;
        c.beginPath(); c.arc(sx, sy, active ? 5 : 3.5, 0, 2 * Math.PI); c.fill();
        if (active && (p.x == null || p.z == null)) { c.strokeStyle = '#fff'; c.lineWidth = 1; c.stroke(); }
        // Frame labels only where they do not overlap (first, last, selected, then every ~LABEL_GAP_PX).
        const spaced = !lastLabel || Math.hypot(sx - lastLabel[0], sy - lastLabel[1]) >= LABEL_GAP_PX;
        if (active && (i === 0 || i === list.length - 1 || i === selected || spaced)) {
          c.fillStyle = '#cbd5e1'; c.font = '10px sans-serif'; c.fillText(`${p.frame}`, sx + 6, sy - 6);
          lastLabel = [sx, sy]; labels++;
        }
      });
      c.globalAlpha = 1;
    }
    top.dataset.labels = String(labels);   // how many frame labels are drawn (read by the browser tests)
    if (stroke) {
      c.strokeStyle = '#fde68a'; c.lineWidth = 2; c.setLineDash([5, 4]);
      c.beginPath(); stroke.forEach(([x, z], i) => { const [sx, sy] = toScreen(x, z); i ? c.lineTo(sx, sy) : c.moveTo(sx, sy); }); c.stroke();
      c.setLineDash([]);
    }
  }
  function drawCurve() {
    const c = ctxCurve, W = curve.width, H = curve.height;
    c.clearRect(0, 0, W, H); c.fillStyle = '#0f172a'; c.fillRect(0, 0, W, H);
    c.font = '10px sans-serif'; c.lineWidth = 1;
    for (let y = 0; y <= 2; y += 0.5) {
      c.strokeStyle = y === 0 ? '#475569' : '#1e293b'; const sy = curveY(y);
      c.beginPath(); c.moveTo(30, sy); c.lineTo(W - 15, sy); c.stroke(); c.fillStyle = '#94a3b8'; c.fillText(y.toFixed(1), 4, sy + 3);
    }
    for (let s = 0; s <= (state.length - 1) / state.fps; s += 1) {
      const sx = curveX(s * state.fps); c.fillStyle = '#94a3b8'; c.fillText(`${s}s`, sx - 5, H - 4);
      c.strokeStyle = '#1e293b'; c.beginPath(); c.moveTo(sx, 10); c.lineTo(sx, H - 18); c.stroke();
    }
    const list = [...pts()].sort((a, b) => a.frame - b.frame), col = jointColor(state.active);
    c.strokeStyle = col; c.lineWidth = 2; c.beginPath();
    list.filter((p) => p.y != null).forEach((p, i) => { const [sx, sy] = curveProject(p); i ? c.lineTo(sx, sy) : c.moveTo(sx, sy); });
    c.stroke();
    pts().forEach((p, i) => {
      const [sx, sy] = curveProject(p);
      c.beginPath(); c.arc(sx, sy, 5, 0, 2 * Math.PI);
      if (p.y == null) { c.strokeStyle = col; c.stroke(); } else { c.fillStyle = i === selected ? '#fff' : col; c.fill(); }
    });
  }
  function drawBody() {
    const d = sk.diagram, has = new Set(Object.keys(state.joints).filter((k) => state.joints[k].length));
    let html = '';
    sk.parents.forEach((p, j) => { if (p >= 0) html += `<line x1="${d[p][0]}" y1="${-d[p][1]}" x2="${d[j][0]}" y2="${-d[j][1]}"/>`; });
    sk.names.forEach((n, j) => {
      const cls = [has.has(n) ? 'has-keys' : '', n === state.active ? 'active' : ''].join(' ');
      html += `<circle data-joint="${n}" class="${cls}" cx="${d[j][0]}" cy="${-d[j][1]}" r="0.045"><title>${n}</title></circle>`;
    });
    svg.innerHTML = html;
  }
  function renderAll() {
    const sel = $('.sk-joint');
    if (sel.options.length !== sk.names.length) sel.innerHTML = sk.names.map((n) => `<option value="${n}">${n.replace('_', ' ')}</option>`).join('');
    sel.value = state.active;
    drawTop(); drawCurve(); drawBody();
    const n = pts().length, frames = pts().map((p) => p.frame);
    const total = Object.values(state.joints).reduce((a, l) => a + l.length, 0);
    const used = Object.values(state.joints).filter((l) => l.length).length;
    const sel_txt = selected >= 0 && pts()[selected] ? ` · selected frame ${pts()[selected].frame} (${(pts()[selected].frame / state.fps).toFixed(2)} s)` : '';
    $('.sk-status').textContent = `${state.active}: ${n} keyframe${n === 1 ? '' : 's'}` +
      (n ? ` (frames ${Math.min(...frames)}–${Math.max(...frames)})` : '') + sel_txt +
      ` · ${used} joint(s), ${total} keys in all · ` +
      (mode === 'draw' ? 'drag on the floor to draw a path' : 'click to add, drag to move, right-click / Delete to remove');
  }

  // ------------------------------------------------------------------ interaction
  function addPointAt(x, z) {
    // New point's frame: half a second after the last key, else the middle of the widest gap.
    const list = pts(), frames = list.map((p) => p.frame).sort((a, b) => a - b), used = new Set(frames);
    let f = frames.length ? frames[frames.length - 1] + Math.round(state.fps / 2) : clampFrame(+$('.sk-start').value || 0);
    if (f > state.length - 1) {
      const edges = [-1, ...frames, state.length];
      let best = 0;
      for (let i = 1; i < edges.length; i++) if (edges[i] - edges[i - 1] > edges[best + 1] - edges[best]) best = i - 1;
      f = Math.floor((edges[best] + edges[best + 1]) / 2);
    }
    f = clampFrame(f);
    if (used.has(f) || f < 0) { $('.sk-status').textContent = 'no free frame left for a new point: delete one first'; return; }
    list.push({frame: f, x: +x.toFixed(3), y: heightValue(), z: +z.toFixed(3)});
    list.sort((a, b) => a.frame - b.frame);
    selected = list.findIndex((p) => p.frame === f);
  }
  function finishStroke() {
    if (!stroke || stroke.length < 2) { stroke = null; renderAll(); return; }
    const start = clampFrame(+$('.sk-start').value || 0), end = Math.max(start, clampFrame(+$('.sk-end').value));
    const n = Math.max(1, Math.min(end - start + 1, Math.round(+$('.sk-keys').value) || 8));
    const sampled = resample(stroke, n), y = heightValue(), seen = new Set(), out = [];
    sampled.forEach(([x, z], k) => {
      const f = clampFrame(n === 1 ? end : start + (end - start) * k / (n - 1));   // snap to frames
      if (!seen.has(f)) { seen.add(f); out.push({frame: f, x: +x.toFixed(3), y, z: +z.toFixed(3)}); }
    });
    state.joints[state.active] = out;
    stroke = null; selected = -1;
    commit();
  }
  top.addEventListener('pointerdown', (ev) => {
    if (ev.button === 2) return;
    const [px, py] = canvasXY(top, ev);
    top.setPointerCapture(ev.pointerId);
    if (mode === 'draw') { stroke = [toWorld(px, py)]; return; }
    const hit = nearest(px, py, pts(), topProject);
    if (hit >= 0) { selected = hit; drag = {canvas: 'top', index: hit}; }
    else { const [x, z] = toWorld(px, py); addPointAt(x, z); drag = {canvas: 'top', index: selected, added: true}; }
    renderAll();
  });
  top.addEventListener('pointermove', (ev) => {
    const [px, py] = canvasXY(top, ev);
    if (stroke) { stroke.push(toWorld(px, py)); drawTop(); return; }
    if (drag && drag.canvas === 'top' && pts()[drag.index]) {
      const [x, z] = toWorld(px, py); const p = pts()[drag.index];
      p.x = +x.toFixed(3); p.z = +z.toFixed(3); drag.moved = true; drawTop();
    }
  });
  const endPointer = () => {
    if (stroke) { finishStroke(); return; }
    if (drag) { drag = null; commit(); }
  };
  top.addEventListener('pointerup', endPointer);
  top.addEventListener('pointercancel', endPointer);
  top.addEventListener('contextmenu', (ev) => {
    ev.preventDefault();
    const [px, py] = canvasXY(top, ev); const hit = nearest(px, py, pts(), topProject);
    if (hit >= 0) { pts().splice(hit, 1); selected = -1; commit(); }
  });
  top.addEventListener('wheel', (ev) => {
    ev.preventDefault();
    view.scale = Math.max(15, Math.min(200, view.scale * (ev.deltaY < 0 ? 1.1 : 1 / 1.1))); drawTop();
  }, {passive: false});
  curve.addEventListener('pointerdown', (ev) => {
    const [px, py] = canvasXY(curve, ev); const hit = nearest(px, py, pts(), curveProject);
    if (hit >= 0) { selected = hit; drag = {canvas: 'curve', index: hit}; curve.setPointerCapture(ev.pointerId); renderAll(); }
  });
  curve.addEventListener('pointermove', (ev) => {
    if (!drag || drag.canvas !== 'curve' || !pts()[drag.index]) return;
    const [px, py] = canvasXY(curve, ev); const p = pts()[drag.index];
    const f = curveFrame(px);
    if (!pts().some((q, i) => i !== drag.index && q.frame === f)) p.frame = f;
    p.y = +Math.max(-1, Math.min(3, curveHeight(py))).toFixed(3);
    drawCurve();
  });
  curve.addEventListener('pointerup', () => { if (drag) { drag = null; pts().sort((a, b) => a.frame - b.frame); commit(); } });
  curve.addEventListener('contextmenu', (ev) => {
    ev.preventDefault();
    const [px, py] = canvasXY(curve, ev); const hit = nearest(px, py, pts(), curveProject);
    if (hit >= 0) { pts().splice(hit, 1); selected = -1; commit(); }
  });
  element.addEventListener('keydown', (ev) => {
    if ((ev.key === 'Delete' || ev.key === 'Backspace') && selected >= 0 && ev.target.tagName !== 'INPUT') {
      pts().splice(selected, 1); selected = -1; commit();
    }
  });
  top.tabIndex = 0; curve.tabIndex = 0;
  svg.addEventListener('click', (ev) => {
    const j = ev.target.getAttribute && ev.target.getAttribute('data-joint');
    if (j) { state.active = j; selected = -1; props.value = JSON.stringify(state); trigger('sketch'); renderAll(); }
  });
  $('.sk-joint').addEventListener('change', (ev) => { state.active = ev.target.value; selected = -1; props.value = JSON.stringify(state); trigger('sketch'); renderAll(); });
  element.querySelectorAll('.sk-mode').forEach((b) => b.addEventListener('click', () => {
    mode = b.dataset.mode;
    element.querySelectorAll('.sk-mode').forEach((o) => o.classList.toggle('active', o === b));
    renderAll();
  }));
  $('.sk-height').addEventListener('change', () => {   // per-point height for the selected point
    if (selected >= 0 && pts()[selected]) { pts()[selected].y = heightValue(); commit(); }
  });
  $('.sk-apply-height').addEventListener('click', () => { const y = heightValue(); pts().forEach((p) => { p.y = y; }); commit(); });
  $('.sk-clear').addEventListener('click', () => { state.joints[state.active] = []; selected = -1; commit(); });

  watch('value', load);   // Python replaced the value (preset, table edit, JSON import)
  load();
})();

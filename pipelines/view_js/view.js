// `oar view`'s page: the scene JSON that pipelines/view.py writes into <script id="scene">, drawn with plotly.js.
// Scores are integers q = ceil(p * SCALE), one per pair and predicate column, base64 little-endian uint16; a row
// is shown at threshold t when q > round(t * SCALE), which is p > t exactly (graph.json's rule).
"use strict";
(function () {
  const S = JSON.parse(document.getElementById("scene").textContent);
  const SCALE = 10000;
  const PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
    "#bcbd22", "#17becf", "#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d",
    "#31a354", "#756bb1", "#636363"];
  const KIND_COLOUR = { directional: "#1f4e9c", independent: "#d9730d", wrong: "#c00000", missed: "#8c8c8c" };
  const directional = new Set(S.directional);
  const K = S.objects.length;
  const R = S.predicates.length;
  const uint16 = (b64) => {
    const bytes = Uint8Array.from(atob(b64), (ch) => ch.charCodeAt(0));
    const view = new DataView(bytes.buffer);
    return Uint16Array.from({ length: bytes.length / 2 }, (_, i) => view.getUint16(2 * i, true));
  };
  const PAIRS = uint16(S.pairs);  // (pairs, 2) subject and object indices
  for (const f of S.frames) {
    f.scores = uint16(f.q);
    f.inGT = new Set(f.gt);
  }
  const LIST_MAX = 1000;   // rows listed, best first: a 50-object scan has 63,700 pair-predicate scores a frame
  const ARROWS_MAX = 300;  // rows drawn as arrows, best first
  const LIFT = 0.12;  // metres an arrow's midpoint rises per colour drawn before it

  // Frames in yaw order, so that moving the control turns the observer one way.
  const order = S.frames.map((f, i) => i).sort((a, b) => S.frames[a].yaw - S.frames[b].yaw);
  const state = { frame: order[0], threshold: S.threshold, shown: new Set(S.predicates.map((p, c) => c)),
    selected: null };

  const el = (tag, attrs, text) => {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
    if (text !== undefined) e.textContent = text;
    return e;
  };

  // ------------------------------------------------------------------------------------------ the page's parts
  const side = el("div", { id: "side" });
  const plot = el("div", { id: "plot" });
  document.body.append(plot, side);
  side.append(el("h1", {}, `${S.scan}`), el("p", { class: "source" },
    `${S.source}: ${K} objects, ${S.frames.length} frame(s)` + (S.has_gt ? ", with ground truth" : "")));

  const yawBox = el("div", { class: "control" });
  const yaw = el("input", { id: "yaw", type: "range", min: 0, max: order.length - 1, step: 1, value: 0 });
  const yawLabel = el("span", { id: "yaw-label" });
  yawBox.append(el("label", { for: "yaw" }, "observer yaw "), yaw, yawLabel);

  const thrBox = el("div", { class: "control" });
  const thr = el("input", { id: "threshold", type: "range", min: 0, max: 0.99, step: 0.01,
    value: S.threshold });
  const thrLabel = el("span", { id: "threshold-label" });
  thrBox.append(el("label", { for: "threshold" }, "probability > "), thr, thrLabel);

  const predBox = el("details", { id: "predicates", class: "control" });
  predBox.append(el("summary", {}, "predicates"));
  S.predicates.forEach((name, c) => {
    const box = el("input", { type: "checkbox", id: `pred-${c}`, "data-column": c });
    box.checked = true;
    const lab = el("label", { for: `pred-${c}` }, name + (directional.has(c) ? " (directional)" : ""));
    const row = el("div");
    row.append(box, lab);
    predBox.append(row);
    box.addEventListener("change", () => {
      if (box.checked) state.shown.add(c); else state.shown.delete(c);
      draw();
    });
  });

  const pick = el("select", { id: "object-select" });
  pick.append(el("option", { value: "" }, "click an object, or choose it here"));
  S.objects.forEach((o, k) => pick.append(el("option", { value: k }, S.frames[state.frame].labels[k][0]
    .split("\n")[0])));
  const objectBox = el("div", { id: "object" });
  const legend = el("p", { class: "legend" });
  legend.innerHTML = `<span style="color:${KIND_COLOUR.directional}">■ directional</span> ` +
    `<span style="color:${KIND_COLOUR.independent}">■ observer-independent</span>` +
    (S.has_gt ? ` <span style="color:${KIND_COLOUR.wrong}">■ wrong</span> ` +
      `<span style="color:${KIND_COLOUR.missed}">■ missed</span>` : "");
  const count = el("p", { id: "count" });
  const list = el("ul", { id: "relations" });
  side.append(yawBox, thrBox, predBox, legend, el("h2", {}, "object"), pick, objectBox,
    el("h2", {}, "relations"), count, list);

  // ------------------------------------------------------------------------------------------ what is shown
  const centroids = S.objects.map((o) => [o.x, o.y, o.z].map((a) => a.reduce((s, v) => s + v, 0) / a.length / 1000));
  const tops = S.objects.map((o) => Math.max(...o.z) / 1000);
  const POINTS = { x: [], y: [], z: [], object: [], colour: [] };
  S.objects.forEach((o, k) => o.x.forEach((_, i) => {
    POINTS.x.push(o.x[i] / 1000); POINTS.y.push(o.y[i] / 1000); POINTS.z.push(o.z[i] / 1000);
    POINTS.object.push(k); POINTS.colour.push(PALETTE[k % PALETTE.length]);
  }));

  function judged(frame, c) {
    return S.has_gt && (frame.judged_directional || !directional.has(c));
  }

  // Each shown row: {s, o, c, p, state} with state predicted (no ground truth), correct, wrong or missed.
  function shownRows() {
    const f = S.frames[state.frame];
    const t = Math.round(state.threshold * SCALE);
    const out = [];
    for (let i = 0; i < f.scores.length; i++) {
      const c = i % R, q = f.scores[i];
      const gt = f.inGT.has(i);
      if ((q <= t && !gt) || !state.shown.has(c)) continue;
      const j = judged(f, c);
      let st;
      if (q > t) st = !j ? "predicted" : (gt ? "correct" : "wrong");
      else if (j) st = "missed";
      else continue;
      const e = (i - c) / R;
      out.push({ s: PAIRS[2 * e], o: PAIRS[2 * e + 1], c, p: q / SCALE, state: st });
    }
    return out;
  }

  function name(k) {  // "class [id]": the label's first line
    return S.frames[state.frame].labels[k][0].split("\n")[0];
  }

  function item(r) {
    const kind = directional.has(r.c) ? "directional" : "independent";
    const li = el("li", { "data-s": S.objects[r.s].id, "data-o": S.objects[r.o].id,
      "data-predicate": S.predicates[r.c], "data-score": r.p.toFixed(4), "data-state": r.state,
      "data-kind": kind, class: `${kind} ${r.state}` });
    li.textContent = `${name(r.s)} — ${S.predicates[r.c]} → ${name(r.o)}  ${r.p.toFixed(3)}` +
      (r.state === "wrong" ? "  ✗ not in GT" : r.state === "missed" ? "  (GT, missed)" : "");
    return li;
  }

  function colourOf(r) {
    if (r.state === "wrong" || r.state === "missed") return KIND_COLOUR[r.state];
    return directional.has(r.c) ? KIND_COLOUR.directional : KIND_COLOUR.independent;
  }

  function traces(rows) {
    const f = S.frames[state.frame];
    // Trace 0: every object's points (one trace: WebGL draws it at once); customdata is the object's index.
    // Text is laid out as the scene's SVG annotations (layoutFor): WebGL text is triangulated glyph by glyph.
    const out = [{ type: "scatter3d", mode: "markers", x: POINTS.x, y: POINTS.y, z: POINTS.z,
      customdata: POINTS.object, marker: { size: 2, color: POINTS.colour },
      hovertext: POINTS.object.map((k) => name(k)), hoverinfo: "text", showlegend: false }];
    // One line trace and one cone trace per colour: the arrows subject -> object through a midpoint raised by
    // LIFT per colour (so the colours of one pair do not hide each other), heads at the object's end.
    const byColour = {};
    for (const r of rows) (byColour[colourOf(r)] ||= []).push(r);
    Object.entries(byColour).forEach(([colour, rs], n) => {
      const x = [], y = [], z = [], hx = [], hy = [], hz = [], u = [], v = [], w = [], text = [];
      for (const r of rs) {
        const a = centroids[r.s], b = centroids[r.o];
        const m = [0, 1, 2].map((i) => (a[i] + b[i]) / 2);
        m[2] += LIFT * (n + 1);
        const d = [0, 1, 2].map((i) => b[i] - m[i]);
        const len = Math.hypot(...d) || 1;
        x.push(a[0], m[0], b[0], null); y.push(a[1], m[1], b[1], null); z.push(a[2], m[2], b[2], null);
        hx.push(b[0] - 0.1 * d[0]); hy.push(b[1] - 0.1 * d[1]); hz.push(b[2] - 0.1 * d[2]);
        u.push(d[0] / len); v.push(d[1] / len); w.push(d[2] / len);
        text.push(`${name(r.s)} ${S.predicates[r.c]} ${name(r.o)} (${r.p.toFixed(3)})`);
      }
      out.push({ type: "scatter3d", mode: "lines", x, y, z, line: { color: colour, width: 3 }, hoverinfo: "skip",
        showlegend: false });
      out.push({ type: "cone", x: hx, y: hy, z: hz, u, v, w, sizemode: "raw", sizeref: 0.15, anchor: "tip",
        colorscale: [[0, colour], [1, colour]], showscale: false, hovertext: text, hoverinfo: "text" });
    });
    const ob = f.observer;
    out.push({ type: "scatter3d", mode: "markers", x: [ob.position[0]], y: [ob.position[1]],
      z: [ob.position[2]], hovertext: [`observer ψ = ${f.yaw}°`], marker: { size: 8, color: "#000000",
        symbol: "diamond" }, hoverinfo: "text", showlegend: false });
    out.push({ type: "cone", x: [ob.position[0] + 0.3 * ob.heading[0]], y: [ob.position[1] + 0.3 * ob.heading[1]],
      z: [ob.position[2]], u: [ob.heading[0]], v: [ob.heading[1]], w: [0], sizemode: "raw", sizeref: 0.3,
      anchor: "tip", colorscale: [[0, "#000000"], [1, "#000000"]], showscale: false, hoverinfo: "skip" });
    return out;
  }

  function showObject(rows) {
    objectBox.replaceChildren();
    if (state.selected === null) return;
    const k = state.selected;
    objectBox.append(el("p", { class: "selected" }, name(k)));
    const mine = el("ul", { id: "object-relations" });
    rows.filter((r) => r.s === k || r.o === k).forEach((r) => mine.append(item(r)));
    if (!mine.children.length) mine.append(el("li", {}, "no relation shown"));
    objectBox.append(mine);
  }

  function layoutFor() {
    const f = S.frames[state.frame];
    const ob = f.observer.position;
    const labels = S.objects.map((o, k) => ({ x: centroids[k][0], y: centroids[k][1], z: tops[k],
      text: name(k), showarrow: false, yshift: 8, font: { size: 11, color: f.labels[k][1] ? "#c00000" : "#111111" },
      bgcolor: "rgba(255,255,255,0.6)" }));
    labels.push({ x: ob[0], y: ob[1], z: ob[2], text: `observer ψ = ${f.yaw}°`, showarrow: false, yshift: -14,
      font: { size: 11, color: "#000000" } });
    return { margin: { l: 0, r: 0, t: 0, b: 0 }, uirevision: "keep", showlegend: false,
      scene: { aspectmode: "data", xaxis: { title: { text: "x (m)" } }, yaxis: { title: { text: "y (m)" } },
        zaxis: { title: { text: "z (m)" } }, annotations: labels } };
  }

  function draw() {
    const f = S.frames[state.frame];
    yawLabel.textContent = `ψ = ${f.yaw}° (frame θ = ${f.theta}°)` +
      (S.has_gt && !f.judged_directional ? ": directional ground truth undefined" : "");
    thrLabel.textContent = state.threshold.toFixed(2);
    const rows = shownRows();
    rows.sort((a, b) => b.p - a.p);
    list.replaceChildren(...rows.slice(0, LIST_MAX).map(item));
    count.textContent = `${rows.length} shown` + (rows.length > LIST_MAX ? `, the best ${LIST_MAX} listed` : "") +
      (rows.length > ARROWS_MAX ? `, the best ${ARROWS_MAX} drawn` : "");
    showObject(rows);
    Plotly.react(plot, traces(rows.slice(0, ARROWS_MAX)), layoutFor(), { displaylogo: false, responsive: true });
  }

  yaw.addEventListener("input", () => { state.frame = order[Number(yaw.value)]; draw(); });
  thr.addEventListener("input", () => { state.threshold = Number(thr.value); draw(); });
  pick.addEventListener("change", () => { state.selected = pick.value === "" ? null : Number(pick.value); draw(); });

  draw();
  plot.on("plotly_click", (ev) => {
    // The scene emits clicks from its render loop while the button is held, and drawing renders: draw once per
    // new selection, after the event.
    const pt = ev.points[0];
    if (pt.curveNumber !== 0 || pt.customdata === state.selected) return;
    state.selected = pt.customdata;
    pick.value = String(pt.customdata);
    setTimeout(draw, 0);
  });
  document.body.setAttribute("data-ready", "1");
})();

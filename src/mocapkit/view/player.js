// mocapkit view: a 3D marker player drawn on a 2D canvas. No network, no library.
// Data: #mk-meta (JSON), #mk-pos (float32 x,y,z per shown frame and marker, base64),
// #mk-status (uint8 per shown frame and marker: 0 missing, 1 observed, 2 filled),
// #mk-centre (float32 x,y,z per shown frame: the smoothed body centre).
(function () {
  "use strict";
  var $ = function (id) { return document.getElementById(id); };

  function bytes(id) {
    var s = atob($(id).textContent.replace(/\s+/g, ""));
    var u = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) u[i] = s.charCodeAt(i);
    return u;
  }

  var META, P, S, C, F, M;
  var state = { frame: 0, playing: false, speed: 1, az: -0.9, el: 0.35, zoom: 1,
                follow: true, links: true, hover: -1, last: 0, acc: 0 };
  var view, ctx, tl, tctx, strip, basis, tip;

  // -- geometry -------------------------------------------------------------------------
  // world -> z-up frame: (x_a, x_b, x_up) with a, b the next axes cyclically (right-handed);
  // a downward up axis flips the second axis too, so handedness is kept
  function makeBasis(axis, sign) {
    var a = (axis + 1) % 3, b = (axis + 2) % 3;
    return function (x, y, z) {
      var p = [x, y, z];
      return [p[a], sign * p[b], sign * p[axis]];
    };
  }

  function camera(w, h) {
    var c = state.follow ? centreAt(state.frame) : META.centre;
    var t = basis(c[0], c[1], c[2]);
    var r = (state.follow ? META.radius_frame : META.radius) * 2.6 / state.zoom;
    var ce = Math.cos(state.el), se = Math.sin(state.el);
    var ca = Math.cos(state.az), sa = Math.sin(state.az);
    var eye = [t[0] + r * ce * ca, t[1] + r * ce * sa, t[2] + r * se];
    var f = [-ce * ca, -ce * sa, -se];
    var rt = [f[1], -f[0], 0], n = Math.hypot(rt[0], rt[1]) || 1;
    rt = [rt[0] / n, rt[1] / n, 0];
    var up = [rt[1] * f[2] - rt[2] * f[1], rt[2] * f[0] - rt[0] * f[2],
              rt[0] * f[1] - rt[1] * f[0]];
    var foc = 0.5 * h / Math.tan(0.5 * 0.75);
    return { eye: eye, f: f, r: rt, u: up, foc: foc, cx: w / 2, cy: h / 2, target: t };
  }

  function project(cam, q) {  // q in the z-up frame; returns [sx, sy, depth] or null
    var d = [q[0] - cam.eye[0], q[1] - cam.eye[1], q[2] - cam.eye[2]];
    var z = d[0] * cam.f[0] + d[1] * cam.f[1] + d[2] * cam.f[2];
    if (z <= 1e-9) return null;
    var x = d[0] * cam.r[0] + d[1] * cam.r[1] + d[2] * cam.r[2];
    var y = d[0] * cam.u[0] + d[1] * cam.u[1] + d[2] * cam.u[2];
    return [cam.cx + cam.foc * x / z, cam.cy - cam.foc * y / z, z];
  }

  function centreAt(f) { return [C[3 * f], C[3 * f + 1], C[3 * f + 2]]; }

  // -- drawing --------------------------------------------------------------------------
  var screen = [];  // projected markers of the current frame, for hovering

  function drawGrid(cam) {
    var step = META.grid_step, half = 6 * step;
    var gx = Math.round(cam.target[0] / step) * step, gy = Math.round(cam.target[1] / step) * step;
    var z = META.floor;
    ctx.strokeStyle = "#d8dde3";
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (var k = -6; k <= 6; k++) {
      segment(cam, [gx + k * step, gy - half, z], [gx + k * step, gy + half, z]);
      segment(cam, [gx - half, gy + k * step, z], [gx + half, gy + k * step, z]);
    }
    ctx.stroke();
  }

  function segment(cam, a, b) {
    var p = project(cam, a), q = project(cam, b);
    if (!p || !q) return;
    ctx.moveTo(p[0], p[1]);
    ctx.lineTo(q[0], q[1]);
  }

  function drawAxes(h) {
    var cam = camera(120, 120), o = [60, h - 60], names = ["X", "Y", "Z"];
    var cols = ["#d62728", "#2ca02c", "#1f77b4"];
    for (var k = 0; k < 3; k++) {
      var e = [0, 0, 0];
      e[k] = 1;
      var v = basis(e[0], e[1], e[2]);
      var x = v[0] * cam.r[0] + v[1] * cam.r[1] + v[2] * cam.r[2];
      var y = v[0] * cam.u[0] + v[1] * cam.u[1] + v[2] * cam.u[2];
      ctx.strokeStyle = cols[k];
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.moveTo(o[0], o[1]);
      ctx.lineTo(o[0] + 32 * x, o[1] - 32 * y);
      ctx.stroke();
      ctx.fillStyle = cols[k];
      ctx.font = "12px sans-serif";
      ctx.fillText(names[k], o[0] + 40 * x - 4, o[1] - 40 * y + 4);
    }
  }

  function draw() {
    var w = view.width, h = view.height, dpr = window.devicePixelRatio || 1;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, w, h);
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    w /= dpr; h /= dpr;
    var cam = camera(w, h), f = state.frame, base = f * M;
    drawGrid(cam);
    screen = [];
    for (var m = 0; m < M; m++) {
      var s = S[base + m];
      if (s === 0) { screen.push(null); continue; }
      var i = 3 * (base + m);
      screen.push(project(cam, basis(P[i], P[i + 1], P[i + 2])));
    }
    if (state.links) {
      ctx.lineWidth = 2;
      for (var k = 0; k < META.links.length; k++) {
        var a = META.links[k][0], b = META.links[k][1], p = screen[a], q = screen[b];
        if (!p || !q) continue;
        var dashed = S[base + a] === 2 || S[base + b] === 2;
        ctx.setLineDash(dashed ? [4, 3] : []);
        ctx.strokeStyle = META.link_colours[k];
        ctx.lineWidth = META.link_colours[k] === META.cross_colour ? 1 : 2.5;
        ctx.beginPath();
        ctx.moveTo(p[0], p[1]);
        ctx.lineTo(q[0], q[1]);
        ctx.stroke();
      }
      ctx.setLineDash([]);
    }
    var order = [];
    for (m = 0; m < M; m++) if (screen[m]) order.push(m);
    order.sort(function (x, y) { return screen[y][2] - screen[x][2]; });
    for (var j = 0; j < order.length; j++) {
      m = order[j];
      var sp = screen[m], unl = META.unlabeled[m];
      var rad = Math.max(2.5, Math.min(9, cam.foc * META.marker_size / sp[2]));
      if (unl) rad *= 0.75;
      ctx.beginPath();
      ctx.arc(sp[0], sp[1], rad, 0, 2 * Math.PI);
      if (S[base + m] === 2) {  // filled: a ring
        ctx.fillStyle = "#ffffff";
        ctx.fill();
        ctx.lineWidth = 2.5;
        ctx.strokeStyle = META.colours[m];
        ctx.stroke();
      } else {
        ctx.fillStyle = META.colours[m];
        ctx.fill();
        if (m === state.hover) {
          ctx.lineWidth = 2;
          ctx.strokeStyle = "#000000";
          ctx.stroke();
        }
      }
    }
    drawAxes(h);
    if (!state.playing) markPoints();
    $("mk-frame").textContent = frameText(f);
    $("mk-slider").value = String(f);
    drawStripCursor();
  }

  // where the markers of the frame shown were drawn, in page pixels (for headless tests)
  function markPoints() {
    var r = view.getBoundingClientRect(), out = [];
    for (var m = 0; m < screen.length; m++) {
      if (screen[m]) out.push([m, Math.round(r.left + screen[m][0]), Math.round(r.top + screen[m][1])]);
    }
    view.setAttribute("data-points", JSON.stringify(out));
  }

  function frameText(f) {
    var row = META.rows_start + f * META.every;
    var t = row / META.rate;
    return "frame " + (META.first_frame + row) + " (row " + row + ", " + t.toFixed(3) +
      " s), " + (f + 1) + " of " + F;
  }

  // -- the timeline strip ---------------------------------------------------------------
  var STRIP_COLOURS = [[214, 39, 40], [190, 205, 214], [255, 158, 40]];  // missing, seen, filled
  var layout = { left: 0, top: 0, row: 4, width: 0 };

  function buildStrip() {
    var w = Math.max(200, tl.clientWidth), dpr = window.devicePixelRatio || 1;
    layout.row = Math.max(2, Math.min(9, Math.floor(420 / Math.max(M, 1))));
    layout.left = layout.row >= 7 ? 90 : 8;
    layout.top = 14;
    layout.width = w - layout.left - 8;
    var h = layout.top + layout.row * M + 4;
    tl.style.height = h + "px";
    tl.width = Math.round(w * dpr);
    tl.height = Math.round(h * dpr);
    strip = document.createElement("canvas");
    var sw = Math.max(1, Math.round(layout.width)), sh = Math.max(1, M);
    strip.width = sw;
    strip.height = sh;
    var sctx = strip.getContext("2d"), img = sctx.createImageData(sw, sh);
    for (var m = 0; m < M; m++) {
      for (var x = 0; x < sw; x++) {
        var f0 = Math.floor(x * F / sw), f1 = Math.max(f0 + 1, Math.floor((x + 1) * F / sw));
        var worst = 1;  // seen < filled < missing
        for (var f = f0; f < f1 && f < F; f++) {
          var s = S[f * M + m];
          if (s === 0) { worst = 0; break; }
          if (s === 2) worst = 2;
        }
        var c = STRIP_COLOURS[worst], o = 4 * (m * sw + x);
        img.data[o] = c[0]; img.data[o + 1] = c[1]; img.data[o + 2] = c[2]; img.data[o + 3] = 255;
      }
    }
    sctx.putImageData(img, 0, 0);
  }

  function drawStripCursor() {
    var dpr = window.devicePixelRatio || 1;
    tctx.setTransform(1, 0, 0, 1, 0, 0);
    tctx.fillStyle = "#ffffff";
    tctx.fillRect(0, 0, tl.width, tl.height);
    tctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    tctx.imageSmoothingEnabled = false;
    tctx.drawImage(strip, layout.left, layout.top, layout.width, layout.row * M);
    if (layout.row >= 7) {
      tctx.fillStyle = "#333333";
      tctx.font = Math.min(11, layout.row + 1) + "px sans-serif";
      for (var m = 0; m < M; m++) {
        tctx.fillText(META.short_labels[m].slice(0, 14), 2,
                      layout.top + layout.row * (m + 1) - 1);
      }
    }
    var x = layout.left + (state.frame + 0.5) * layout.width / F;
    tctx.strokeStyle = "#000000";
    tctx.lineWidth = 1.5;
    tctx.beginPath();
    tctx.moveTo(x, 2);
    tctx.lineTo(x, layout.top + layout.row * M + 2);
    tctx.stroke();
  }

  function stripFrame(ev) {
    var r = tl.getBoundingClientRect(), x = ev.clientX - r.left - layout.left;
    return Math.max(0, Math.min(F - 1, Math.floor(x * F / layout.width)));
  }

  // -- interaction ----------------------------------------------------------------------
  function setFrame(f) {
    state.frame = Math.max(0, Math.min(F - 1, Math.round(f)));
    draw();
  }

  function setPlaying(on) {
    state.playing = on && F > 1;
    $("mk-play").textContent = state.playing ? "pause" : "play";
    if (state.playing) {
      state.last = performance.now();
      state.acc = 0;
      requestAnimationFrame(tick);
    }
  }

  function tick(now) {
    if (!state.playing) return;
    state.acc += (now - state.last) / 1000 * META.rate / META.every * state.speed;
    state.last = now;
    var n = Math.floor(state.acc);
    if (n > 0) {
      state.acc -= n;
      setFrame((state.frame + n) % F);
    }
    requestAnimationFrame(tick);
  }

  function resize() {
    var dpr = window.devicePixelRatio || 1, w = view.clientWidth, h = view.clientHeight;
    view.width = Math.round(w * dpr);
    view.height = Math.round(h * dpr);
    buildStrip();
    draw();
  }

  function hover(ev) {
    var r = view.getBoundingClientRect(), x = ev.clientX - r.left, y = ev.clientY - r.top;
    var best = -1, bd = 100;
    for (var m = 0; m < screen.length; m++) {
      var p = screen[m];
      if (!p) continue;
      var d = (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
      if (d < bd) { bd = d; best = m; }
    }
    if (best !== state.hover) { state.hover = best; draw(); }
    if (best < 0) { tip.style.display = "none"; return; }
    var s = S[state.frame * M + best], i = 3 * (state.frame * M + best);
    tip.textContent = META.labels[best] + (s === 2 ? " (filled)" : "") + "  " +
      [P[i], P[i + 1], P[i + 2]].map(function (v) { return v.toFixed(META.decimals); })
        .join(", ") + " " + META.units;
    tip.style.left = (x + 14) + "px";
    tip.style.top = (y + 8) + "px";
    tip.style.display = "block";
  }

  function bind() {
    $("mk-slider").addEventListener("input", function (e) { setFrame(+e.target.value); });
    $("mk-play").addEventListener("click", function () { setPlaying(!state.playing); });
    $("mk-speed").addEventListener("change", function (e) { state.speed = +e.target.value; });
    $("mk-follow").addEventListener("change", function (e) { state.follow = e.target.checked; draw(); });
    $("mk-links").addEventListener("change", function (e) { state.links = e.target.checked; draw(); });
    document.addEventListener("keydown", function (e) {
      var step = e.shiftKey ? 10 : 1;
      if (e.key === "ArrowRight") setFrame(state.frame + step);
      else if (e.key === "ArrowLeft") setFrame(state.frame - step);
      else if (e.key === " " || e.code === "Space") setPlaying(!state.playing);
      else if (e.key === "Home") setFrame(0);
      else if (e.key === "End") setFrame(F - 1);
      else return;
      e.preventDefault();
    });
    var drag = null;
    view.addEventListener("mousedown", function (e) { drag = [e.clientX, e.clientY]; });
    window.addEventListener("mouseup", function () { drag = null; });
    window.addEventListener("mousemove", function (e) {
      if (!drag) return;
      state.az -= (e.clientX - drag[0]) * 0.01;
      state.el = Math.max(-1.5, Math.min(1.5, state.el + (e.clientY - drag[1]) * 0.01));
      drag = [e.clientX, e.clientY];
      draw();
    });
    view.addEventListener("mousemove", hover);
    view.addEventListener("mouseleave", function () { tip.style.display = "none"; });
    view.addEventListener("wheel", function (e) {
      e.preventDefault();
      state.zoom = Math.max(0.1, Math.min(20, state.zoom * Math.exp(-e.deltaY * 0.001)));
      draw();
    }, { passive: false });
    var scrub = false;
    tl.addEventListener("mousedown", function (e) { scrub = true; setFrame(stripFrame(e)); });
    window.addEventListener("mouseup", function () { scrub = false; });
    tl.addEventListener("mousemove", function (e) {
      if (scrub) setFrame(stripFrame(e));
      var r = tl.getBoundingClientRect();
      var m = Math.floor((e.clientY - r.top - layout.top) / layout.row);
      tl.title = m >= 0 && m < M ? META.labels[m] + ", " + frameText(stripFrame(e)) : "";
    });
    window.addEventListener("resize", resize);
  }

  function init() {
    META = JSON.parse($("mk-meta").textContent);
    P = new Float32Array(bytes("mk-pos").buffer);
    S = bytes("mk-status");
    C = new Float32Array(bytes("mk-centre").buffer);
    M = META.labels.length;
    F = META.frames;
    basis = makeBasis(META.up_axis, META.up_sign);
    view = $("mk-view");
    tl = $("mk-timeline");
    tip = $("mk-tip");
    ctx = view.getContext("2d");
    tctx = tl.getContext("2d");
    $("mk-slider").max = String(Math.max(F - 1, 0));
    bind();
    var h = /frame=(\d+)/.exec(window.location.hash || "");
    if (h) state.frame = Math.max(0, Math.min(F - 1, +h[1]));
    var v = /view=(-?[\d.]+),(-?[\d.]+)/.exec(window.location.hash || "");
    if (v) { state.az = +v[1]; state.el = +v[2]; }
    var z = /size=(\d+)x(\d+)/.exec(window.location.hash || "");  // a fixed view size
    if (z) { view.style.width = z[1] + "px"; view.style.height = z[2] + "px"; }
    resize();
    window.mocapkit = { setFrame: setFrame, play: setPlaying,
                        frame: function () { return state.frame; }, frames: F };
    document.body.setAttribute("data-ready-ms", String(Math.round(performance.now())));
    document.body.setAttribute("data-ready", "1");
  }

  try {
    init();
  } catch (err) {
    document.body.setAttribute("data-error", String(err && err.message || err));
    throw err;
  }
})();

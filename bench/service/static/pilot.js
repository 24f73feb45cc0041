// The pilot's display: the lever on a vertical collective scale about θ0, the task's band,
// the instruction and the run's phase, redrawn on each event of /pilot/stream.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const root = $("pilot");
  const H = 1000; // the scale's height in SVG units
  const MARKER_H = 20;
  // what the tests read: each event's sample index and rig time with its arrival (epoch ms),
  // and the phases in the order shown
  const PILOT = (window.PILOT = { trace: [], phases: [], last: null });
  const TRACE_MAX = 6000;
  let scaleKey = null;

  function y(angleDeg, v) { // up on the screen is the lever up
    return H / 2 - ((angleDeg - v.theta0_deg) / v.scale_deg) * (H / 2);
  }

  function drawTicks(v) {
    const key = `${v.theta0_deg}/${v.scale_deg}`;
    if (key === scaleKey) return;
    scaleKey = key;
    const ticks = $("ticks"), labels = $("scale-labels");
    ticks.replaceChildren(); labels.replaceChildren();
    const n = Math.floor(v.scale_deg);
    for (let i = -n; i <= n; i++) {
      const t = document.createElementNS("http://www.w3.org/2000/svg", "line");
      const ty = y(v.theta0_deg + i, v);
      t.setAttribute("x1", i === 0 ? "0" : "70"); t.setAttribute("x2", "100");
      t.setAttribute("y1", ty); t.setAttribute("y2", ty);
      t.setAttribute("class", i === 0 ? "tick zero" : "tick");
      ticks.appendChild(t);
      if (i !== 0 && i % 2 === 0) {
        const l = document.createElement("span");
        l.textContent = `${i > 0 ? "+" : "−"}${Math.abs(i)}°`;
        l.style.top = `${(ty / H) * 100}%`;
        labels.appendChild(l);
      }
    }
  }

  function phaseText(v) {
    switch (v.phase) {
      case "waiting": return "Get ready";
      case "ramping": return v.countdown_s != null && v.countdown_s > 0
        ? `Starting · measurement in ${Math.ceil(v.countdown_s)} s` : "Starting · settling";
      case "acquiring": {
        const left = v.rig_s_left != null ? ` · ${Math.max(0, Math.ceil(v.rig_s_left))} s left` : "";
        return `Measuring${left}`;
      }
      case "stopping": return "Stopping · keep still";
      case "done": return "Done";
      case "aborted": return "Run stopped";
      default: return "Lever position";
    }
  }

  function draw(v) {
    drawTicks(v);
    const ly = Math.min(H, Math.max(0, y(v.angle_deg, v)));
    const marker = $("marker");
    marker.setAttribute("y", ly - MARKER_H / 2);
    const off = Math.abs(v.angle_deg - v.theta0_deg) > v.scale_deg;
    const outside = v.band_deg != null && Math.abs(v.angle_deg - v.theta0_deg) > v.band_deg;
    marker.setAttribute("class", off ? "off-scale" : outside ? "outside" : "inside");
    const hasTarget = v.target_deg != null;
    $("target").setAttribute("visibility", hasTarget ? "visible" : "hidden");
    const band = $("band");
    if (hasTarget && v.band_deg != null) {
      const top = y(v.target_deg + v.band_deg, v), bottom = y(v.target_deg - v.band_deg, v);
      band.setAttribute("y", top); band.setAttribute("height", bottom - top);
      band.setAttribute("visibility", "visible");
    } else {
      band.setAttribute("visibility", "hidden");
    }
    $("instruction").textContent = v.instruction || "";
    $("phase").textContent = phaseText(v);
    const fill = $("progress-fill");
    const frac = v.phase === "acquiring" && v.progress != null ? v.progress
      : v.phase === "done" || v.phase === "stopping" ? 1 : 0;
    fill.style.width = `${(frac * 100).toFixed(1)}%`;
    $("progress-bar").style.visibility = v.phase === "acquiring" || v.phase === "stopping"
      || v.phase === "done" ? "visible" : "hidden";
    const err = v.angle_deg - v.theta0_deg;
    $("readout").textContent = hasTarget && v.phase !== "done" && v.phase !== "aborted"
      ? `${err >= 0 ? "+" : "−"}${Math.abs(err).toFixed(1)}° from the mark` : "";
    root.dataset.phase = v.phase;
    root.dataset.lost = v.lost ? "true" : "false";
  }

  function connect() {
    const es = new EventSource("/pilot/stream");
    es.addEventListener("open", () => { root.dataset.connected = "true"; });
    es.addEventListener("error", () => { root.dataset.connected = "false"; });
    es.addEventListener("pilot", (msg) => {
      const recv = performance.timeOrigin + performance.now();
      const v = JSON.parse(msg.data);
      PILOT.trace.push([v.k, v.t_rig_s, recv, v.angle_deg]);
      if (PILOT.trace.length > TRACE_MAX) PILOT.trace.splice(0, PILOT.trace.length - TRACE_MAX);
      if (PILOT.phases[PILOT.phases.length - 1] !== v.phase) PILOT.phases.push(v.phase);
      PILOT.last = v;
      root.dataset.connected = "true";
      draw(v);
    });
  }
  connect();
})();

// bdft-bench control room: live plots (uPlot) and connection state on top of htmx + SSE.
(function () {
  "use strict";
  const plots = {};
  const state = { points: 0, lastEstimate: null };
  window.BENCH = Object.assign(window.BENCH || {}, { state: state, plots: plots });

  function width(el) { return Math.max(300, el.clientWidth - 8); }

  function makePlot(id, opts, data) {
    const el = document.getElementById(id);
    if (!el) return null;
    if (plots[id]) { plots[id].destroy(); }
    el.innerHTML = "";
    plots[id] = new uPlot(Object.assign({ width: width(el), height: el.classList.contains("small") ? 140 : 210,
      legend: { show: false } }, opts), data, el);
    return plots[id];
  }

  const band = (c) => ({ stroke: c, width: 1, dash: [4, 4] });

  // gain (log), phase and coherence with 95 % bounds; extra traces (decomposition) optional
  function drawBode(title, f, gain, lo, hi, phase, phaseHw, coh, extra) {
    document.getElementById("bode-title").textContent = title;
    // a bound that is not finite comes as null (strict JSON), and a lower bound of 0 has no
    // place on a log axis: no band at those lines
    const open = (i) => hi[i] === null || lo[i] === null || !(lo[i] > 0);
    lo = lo.map((v, i) => (open(i) ? null : v));
    hi = hi.map((v, i) => (open(i) ? null : v));
    const g = [f, gain, lo, hi], gs = [{ label: "f (Hz)" },
      { label: "|H|", stroke: "#1f77b4", width: 2 },
      Object.assign({ label: "95 % lo" }, band("#1f77b4")), Object.assign({ label: "95 % hi" }, band("#1f77b4"))];
    (extra || []).forEach((t) => { g.push(t.gain); gs.push({ label: t.label, stroke: t.color, width: 1.5 }); });
    makePlot("bode-gain", {
      title: "gain", scales: { x: { time: false }, y: { distr: 3 } }, series: gs,
      bands: [{ series: [3, 2], fill: "rgba(31,119,180,0.15)" }],
      // uPlot's default labels round a log axis's ticks under 0.001 to "0"
      axes: [{ label: "frequency (Hz)" }, { label: "gain (" + (window.BENCH.unit || "out/in") + ")",
        values: (u, ticks) => ticks.map((v) => (v === null ? "" : Math.abs(v) >= 0.001
          ? String(Number(v.toPrecision(2))) : v.toExponential(0))) }],
    }, g);
    const pl = phase.map((p, i) => (p === null ? null : p - phaseHw[i]));
    const ph = phase.map((p, i) => (p === null ? null : p + phaseHw[i]));
    const p = [f, phase, pl, ph], ps = [{ label: "f (Hz)" }, { label: "phase (°)", stroke: "#d62728", width: 2 },
      Object.assign({ label: "95 % lo" }, band("#d62728")), Object.assign({ label: "95 % hi" }, band("#d62728"))];
    (extra || []).forEach((t) => { p.push(t.phase); ps.push({ label: t.label, stroke: t.color, width: 1.5 }); });
    makePlot("bode-phase", {
      title: "phase", scales: { x: { time: false } }, series: ps,
      bands: [{ series: [3, 2], fill: "rgba(214,39,40,0.12)" }],
      axes: [{ label: "frequency (Hz)" }, { label: "phase (°)" }],
    }, p);
    if (coh) {
      makePlot("bode-coh", {
        title: "coherence", scales: { x: { time: false }, y: { range: [0, 1.02] } },
        series: [{ label: "f (Hz)" }, { label: "γ² (–)", stroke: "#2ca02c", width: 2 }],
        axes: [{ label: "frequency (Hz)" }, { label: "coherence γ² (–)" }],
      }, [f, coh]);
    } else if (plots["bode-coh"]) { plots["bode-coh"].destroy(); delete plots["bode-coh"]; }
  }

  function onEstimate(e) {
    if (!e || !e.freq_hz) return;
    state.lastEstimate = e;
    state.points = e.freq_hz.length * e.n_averages;
    window.BENCH.unit = e.unit;
    drawBode("run #" + e.run_id + ": " + e.output + " / " + e.input + ", " + e.n_averages + " averages",
      e.freq_hz, e.gain, e.gain_lo, e.gain_hi, e.phase_deg, e.phase_ci95_deg, e.coherence);
    document.getElementById("estimate-info").textContent =
      e.n_averages + " averages, " + e.freq_hz.length + " lines";
    document.getElementById("bode-panel").dataset.averages = String(e.n_averages);
  }

  // one plot per excited part (the combined test has two: stinger force and seat acceleration)
  function onControl(e) {
    if (!e || !e.freq_hz || !e.error_db) return;
    const part = e.part || 0, id = part ? "control-plot-" + part : "control-plot";
    if (e.part === undefined) {  // a one-part run: no stale plots of other parts
      Object.keys(plots).filter((k) => k.startsWith("control-plot-")).forEach((k) => {
        plots[k].destroy(); delete plots[k];
      });
    }
    const n = e.freq_hz.length, c = (v) => new Array(n).fill(v);
    makePlot(id, {
      title: "frame " + e.frame + (e.channel ? ", " + e.channel : "") + ": control error per line (dB)",
      scales: { x: { time: false }, y: { range: [-Math.max(8, e.abort_db + 1), Math.max(8, e.abort_db + 1)] } },
      series: [{ label: "f (Hz)" }, { label: "error (dB)", stroke: "#9467bd", width: 2 },
        Object.assign({ label: "+" + e.tolerance_db + " dB" }, band("#2ca02c")), Object.assign({ label: "−" + e.tolerance_db + " dB" }, band("#2ca02c")),
        Object.assign({ label: "abort +" + e.abort_db + " dB" }, band("#d62728")), Object.assign({ label: "abort −" + e.abort_db + " dB" }, band("#d62728"))],
      axes: [{ label: "frequency (Hz)" }, { label: "error (dB)" }],
    }, [e.freq_hz, e.error_db, c(e.tolerance_db), c(-e.tolerance_db), c(e.abort_db), c(-e.abort_db)]);
  }

  const cplx = (o) => o.re.map((re, i) => [re, o.im[i]]);
  const mag = (z) => z.map(([a, b]) => Math.hypot(a, b));
  function deg(z) {  // unwrapped phase, degrees
    let prev = null, off = 0;
    return z.map(([a, b]) => {
      let d = Math.atan2(b, a) * 180 / Math.PI + off;
      if (prev !== null) { while (d - prev > 180) { d -= 360; off -= 360; } while (d - prev < -180) { d += 360; off += 360; } }
      prev = d; return d;
    });
  }

  async function plotRun(id, name) {
    const query = name ? "?name=" + encodeURIComponent(name) : "";
    const r = await fetch("/runs/" + id + "/frf" + query, { credentials: "same-origin" });
    if (!r.ok) { showError((await r.json()).detail); return; }
    const d = await r.json(), h = cplx(d.hv);
    window.BENCH.unit = d.output.unit + "/(" + d.input.unit + ")";
    // a combined test's FRF on interleaved lines: how many come from the spline between its
    // actuator's lines
    const own = d.input_axis && d.run && d.run.axes ? "axis's" : "actuator's";
    const between = d.interpolated_hz ? ", " + d.interpolated_hz.length + " of " + d.freq_hz.length +
      " lines between its " + own + " (spline of 1/H)" : "";
    const title = "run #" + id + " (final" + (name ? ", " + name : "") + "): " + d.output.name + " / " + d.input.name + ", " + d.n_averages + " averages" + between;
    if (d.noise_floor) {  // a run in several axes says so of each axis (analysis.frf_base)
      const hi = d.gain_ci95.hi, none = hi.map(() => null);  // no phase to draw
      drawBode(title + " — noise floor: no coupling measured, |H| is below this 95 % bound",
        d.freq_hz, hi, hi, hi, none, none, d.coherence);
      document.getElementById("bode-panel").dataset.noiseFloor = "true";
      return;
    }
    document.getElementById("bode-panel").dataset.noiseFloor = "false";
    drawBode(title, d.freq_hz, mag(h), d.gain_ci95.lo, d.gain_ci95.hi, deg(h), d.phase_ci95_deg.map((v) => (v === null ? 180 : v)), d.coherence);
  }

  // a lever prediction, drawn like a run's final FRF: the predicted H_BDFT and its 95 % bands
  async function plotPrediction(id) {
    const r = await fetch("/predictions/" + id, { credentials: "same-origin" });
    if (!r.ok) { showError((await r.json()).detail); return; }
    const d = await r.json(), p = d.h_bdft, h = cplx(p.hv);
    window.BENCH.unit = "rad/(m/s²)";
    drawBode("prediction #" + id + ": H_BDFT on the new lever (runs " + d.inputs.h_bdft.run +
      ", " + d.inputs.h_fdft.run + ")", p.freq_hz, mag(h), p.gain_ci95.lo, p.gain_ci95.hi, deg(h),
      p.phase_ci95_deg.map((v) => (v === null ? 180 : v)), null);
  }

  async function plotDecomposition(id) {
    const r = await fetch("/ui/subjects/" + id + "/decomposition", { credentials: "same-origin" });
    if (!r.ok) { showError((await r.json()).detail); return; }
    const d = await r.json(), direct = cplx(d.h_bdft_direct), rec = cplx(d.h_bdft_reconstructed), adm = cplx(d.h_adm);
    const extra = [{ label: "H_BDFT reconstructed", color: "#ff7f0e", gain: mag(rec), phase: deg(rec) },
      { label: "H_ADM (rad/N m)", color: "#8c564b", gain: mag(adm), phase: deg(adm) }];
    if (d.exact) {
      const ex = cplx(d.exact.h_bdft);
      extra.push({ label: "H_BDFT exact model", color: "#7f7f7f", gain: mag(ex), phase: deg(ex) });
    }
    window.BENCH.unit = "rad/(m/s²)";
    const g = mag(direct);
    drawBode("subject " + id + ": direct H_BDFT with reconstruction and H_ADM", d.freq_hz, g, g, g, deg(direct),
      g.map(() => 0), null, extra);
  }

  function showError(text) {
    const b = document.getElementById("error-banner");
    b.textContent = text; b.hidden = false;
    clearTimeout(b._t); b._t = setTimeout(() => { b.hidden = true; }, 8000);
  }

  document.body.addEventListener("htmx:sseBeforeMessage", function (evt) {
    const id = evt.target.id;
    if (id === "estimate-sink" || id === "control-sink") {
      evt.preventDefault();
      const data = JSON.parse(evt.detail.data || "{}");
      (id === "estimate-sink" ? onEstimate : onControl)(data);
    }
  });
  document.body.addEventListener("htmx:sseError", function () {
    document.getElementById("conn-banner").hidden = false;
    document.body.dataset.stream = "down";
  });
  document.body.addEventListener("htmx:sseOpen", function () {
    document.getElementById("conn-banner").hidden = true;
    document.body.dataset.stream = "up";
  });
  document.body.addEventListener("htmx:responseError", function (evt) {
    let text = evt.detail.xhr.status + " " + evt.detail.xhr.statusText;
    try { text = evt.detail.xhr.status + ": " + JSON.parse(evt.detail.xhr.responseText).detail; } catch (e) { /* not JSON */ }
    showError(text);
  });
  document.body.addEventListener("htmx:afterSwap", function (evt) {
    if (evt.target.id === "subjects") {  // a new subject: refresh the start form's list
      htmx.ajax("GET", "/ui/subject-options", { target: "#start-subject", swap: "innerHTML" });
    }
  });
  document.body.addEventListener("click", function (evt) {
    const t = evt.target;
    if (t.classList.contains("plot-run")) plotRun(t.dataset.run, t.dataset.frf);
    if (t.classList.contains("plot-decomp")) plotDecomposition(t.dataset.subject);
    if (t.classList.contains("plot-prediction")) plotPrediction(t.dataset.prediction);
  });
  // each action enabled only when it applies: abort while a run is in progress, start while
  // none is (the run fragment says which); a viewer has none (the server refuses them anyway)
  function syncActions() {
    const flag = document.getElementById("run-busy");
    const busy = flag !== null && flag.dataset.busy === "true", can = !!window.BENCH.canAct;
    const set = (sel, on) => document.querySelectorAll(sel).forEach((b) => { b.disabled = !on; });
    set("#abort", can && busy);
    set("#start", can && !busy);
    set("#subject-add, #confirm", can);
  }
  syncActions();
  document.body.addEventListener("htmx:afterSwap", syncActions);
  document.body.addEventListener("htmx:afterSettle", syncActions);
})();

// faultwatch serve: the live page. Data come from the JSON API; updates from
// server-sent events (api/stream). Text from the server is only ever put in
// the page with textContent (never innerHTML), so tag names and comments
// cannot inject markup.
"use strict";

(function () {
  const state = {
    columns: null, // samples as columns (api/samples)
    lastRow: -1,
    chart: null,
    statNames: [],
    useTime: true,
    zoomed: false,
    lastEvent: null,
    lastAck: null,
    lastAcceptance: null,
    selected: null,
    signalCharts: [],
    windowSeconds: "3600",
  };
  const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2"];
  const KIND_LABELS = { "new operating state": "new operating state?" };

  const $ = (id) => document.getElementById(id);

  function el(tag, text, cls) {
    const node = document.createElement(tag);
    if (text !== undefined && text !== null) node.textContent = String(text);
    if (cls) node.className = cls;
    return node;
  }

  async function getJSON(url) {
    const response = await fetch(url, { credentials: "same-origin" });
    if (!response.ok) throw new Error(url + ": " + response.status);
    return response.json();
  }

  function fmt(value) {
    if (value === null || value === undefined) return "";
    if (typeof value === "number") return Number(value.toPrecision(4)).toString();
    return String(value);
  }

  // -- the statistics chart ---------------------------------------------------
  function bandsPlugin(getRanges) {
    return {
      hooks: {
        drawClear: [
          (u) => {
            const ranges = getRanges(u);
            if (!ranges.length) return;
            const ctx = u.ctx;
            ctx.save();
            ctx.fillStyle = "rgba(192, 57, 43, 0.20)";
            for (const [a, b] of ranges) {
              const x0 = u.valToPos(a, "x", true);
              const x1 = u.valToPos(b, "x", true);
              ctx.fillRect(x0, u.bbox.top, Math.max(x1 - x0, 2), u.bbox.height);
            }
            ctx.restore();
          },
        ],
      },
    };
  }

  function alarmRanges() {
    const c = state.columns;
    const out = [];
    if (!c) return out;
    const xs = xValues(c);
    let i = 0;
    while (i < xs.length) {
      if (c.alarm[i]) {
        let j = i;
        while (j + 1 < xs.length && c.alarm[j + 1]) j++;
        out.push([xs[i], xs[j]]);
        i = j + 1;
      } else i++;
    }
    return out;
  }

  function xValues(c) {
    return state.useTime ? c.time : c.row;
  }

  function chartData() {
    const c = state.columns;
    const data = [xValues(c)];
    for (const name of state.statNames) {
      data.push(c[name]);
      data.push(c[name + "_limit"]);
    }
    return data;
  }

  function width(node) {
    return Math.max(320, node.clientWidth || 800);
  }

  function buildChart() {
    const target = $("chart");
    target.textContent = "";
    const series = [{ label: state.useTime ? "time" : "row" }];
    state.statNames.forEach((name, k) => {
      const color = COLORS[k % COLORS.length];
      series.push({ label: name, stroke: color, width: 1 });
      series.push({ label: name + " limit", stroke: color, width: 1, dash: [6, 4] });
    });
    state.chart = new uPlot(
      {
        width: width(target),
        height: 300,
        scales: { x: { time: state.useTime } },
        series: series,
        cursor: { drag: { x: true, y: false } },
        plugins: [bandsPlugin(alarmRanges)],
        hooks: {
          setSelect: [
            (u) => {
              if (u.select.width > 2) state.zoomed = true;
            },
          ],
        },
      },
      chartData(),
      target
    );
  }

  function trimToWindow() {
    const c = state.columns;
    if (state.windowSeconds === "all" || !state.useTime || !c.time.length) return;
    const cut = c.time[c.time.length - 1] - Number(state.windowSeconds);
    let k = 0;
    while (k < c.time.length && c.time[k] !== null && c.time[k] < cut) k++;
    if (k === 0) return;
    for (const key of Object.keys(c)) {
      if (Array.isArray(c[key]) && key !== "statistics") c[key] = c[key].slice(k);
    }
  }

  function showLast() {
    const c = state.columns;
    const n = c.row.length;
    const last = n ? c.row[n - 1] : null;
    const when = n && c.time[n - 1] ? new Date(c.time[n - 1] * 1000).toISOString() : "";
    $("last-sample").textContent =
      n ? "newest sample: row " + last + (when ? " at " + when : "") + " (" + n + " shown)" : "no samples yet";
    $("last-sample").dataset.row = last === null ? "" : String(last);
  }

  async function loadSamples(full) {
    const win = state.windowSeconds;
    if (full || !state.columns) {
      const c = await getJSON("api/samples?seconds=" + encodeURIComponent(win));
      state.columns = c;
      state.statNames = c.statistics;
      state.useTime = c.time.length === 0 || c.time[0] !== null;
      state.lastRow = c.row.length ? c.row[c.row.length - 1] : -1;
      if (c.row.length) buildChart();
      showLast();
      return;
    }
    const add = await getJSON("api/samples?seconds=all&since_row=" + state.lastRow);
    if (!add.row.length) return;
    const c = state.columns;
    if (!state.chart || add.statistics.join() !== state.statNames.join()) {
      return loadSamples(true);
    }
    for (const key of ["row", "time", "alarm"]) c[key] = c[key].concat(add[key]);
    for (const name of state.statNames) {
      c[name] = c[name].concat(add[name]);
      c[name + "_limit"] = c[name + "_limit"].concat(add[name + "_limit"]);
    }
    state.lastRow = c.row[c.row.length - 1];
    trimToWindow();
    state.chart.setData(chartData(), !state.zoomed);
    showLast();
  }

  // -- events -------------------------------------------------------------------
  function eventRow(e) {
    const tr = document.createElement("tr");
    tr.dataset.id = String(e.id);
    tr.className = "kind-" + String(e.kind).replace(/ /g, "-").replace(/[^a-z-]/g, "");
    if (state.selected === e.id) tr.classList.add("selected");
    const blamed = e.blame.slice(0, 3).map((b) => b[0]).join(", ");
    const marks = e.acknowledgements.length ? ["yes"] : [];
    const status = e.new_state ? e.new_state.status : null;
    if (status) marks.push(status === "applied" ? "accepted" : "acceptance " + status);
    const cells = [
      e.id,
      KIND_LABELS[e.kind] || e.kind,
      e.asset,
      e.start_time || e.start,
      e.end_time || e.end,
      e.statistic,
      fmt(e.peak),
      blamed,
      marks.join(", "),
    ];
    for (const cell of cells) tr.appendChild(el("td", cell));
    return tr;
  }

  async function loadEvents() {
    const events = await getJSON("api/events?limit=200");
    const body = $("events").tBodies[0];
    body.textContent = "";
    if (!events.length) {
      const tr = el("tr", null, "empty");
      const td = el("td", "no events");
      td.colSpan = 9;
      tr.appendChild(td);
      body.appendChild(tr);
    }
    for (const e of events) body.appendChild(eventRow(e));
  }

  function blameBars(e) {
    const box = $("blame");
    box.textContent = "";
    if (!e.blame.length) {
      box.appendChild(el("p", "no variables recorded"));
      return;
    }
    const values = e.blame.map((b) => (typeof b[1] === "number" ? Math.abs(b[1]) : null));
    const top = Math.max(...values.filter((v) => v !== null), 1e-12);
    for (const [k, [name, value]] of e.blame.entries()) {
      const row = el("div", null, "bar");
      row.appendChild(el("span", name, "name"));
      const fill = el("span", null, "fill");
      const share = values[k] === null ? 1 : values[k] / top;
      fill.style.width = Math.round(4 + 200 * share) + "px";
      row.appendChild(fill);
      row.appendChild(el("span", value === null ? "all" : fmt(value), "value"));
      box.appendChild(row);
    }
  }

  function signalCharts(e) {
    const box = $("signals");
    box.textContent = "";
    for (const chart of state.signalCharts) chart.destroy();
    state.signalCharts = [];
    const s = e.signals;
    if (!s.row.length) {
      box.appendChild(el("p", "no stored samples around this event"));
      return;
    }
    const useTime = s.time[0] !== null;
    const xs = useTime ? s.time : s.row;
    const at = (row) => {
      let k = 0;
      while (k < s.row.length - 1 && s.row[k] < row) k++;
      return xs[k];
    };
    const range = [[at(e.start), at(Math.max(e.start, e.end - 1))]];
    s.variables.forEach((name, k) => {
      const holder = el("div");
      box.appendChild(holder);
      const chart = new uPlot(
        {
          width: width(box),
          height: 130,
          scales: { x: { time: useTime } },
          series: [{}, { label: name, stroke: COLORS[k % COLORS.length], width: 1 }],
          legend: { show: true },
          plugins: [bandsPlugin(() => range)],
        },
        [xs, s[name]],
        holder
      );
      state.signalCharts.push(chart);
    });
  }

  function showAcks(e) {
    const list = $("acks");
    list.textContent = "";
    if (!e.acknowledgements.length) list.appendChild(el("li", "not acknowledged"));
    for (const a of e.acknowledgements) {
      list.appendChild(el("li", a.at + " · " + a.who + (a.comment ? ": " + a.comment : "")));
    }
  }

  // a new operating state: the tags that moved, the acceptances, the form
  function showNewState(e) {
    const box = $("new-state");
    box.hidden = !e.new_state;
    $("blame-title").textContent = e.new_state ? "Tags that moved (training sd)" : "To blame";
    if (!e.new_state) return;
    const s = e.new_state;
    const moved = s.moved.map((m) => m[0] + " (" + (m[1] >= 0 ? "+" : "") + fmt(m[1]) + " sd)");
    $("new-state-text").textContent =
      "The alarm persists while the plant is steady at new levels of " + moved.join(", ") +
      (s.single_tag ? " (one tag alone: a sensor bias looks the same)" : "") +
      (s.fault_start !== null ? "; it belongs to the alarm that began at row " + s.fault_start : "") +
      ". If this is normal, accept it: the watcher moves its reference to where the plant is " +
      "now at its next commit (refused if the plant is not steady then).";
    const list = $("acceptances");
    list.textContent = "";
    for (const a of s.acceptances) {
      let text = a.at + " · " + a.who + (a.comment ? ": " + a.comment : "") + " · ";
      if (a.status === "applied") {
        const shifts = Object.entries(a.offsets).map(
          ([tag, o]) => tag + " " + (o.sd >= 0 ? "+" : "") + fmt(o.sd) + " sd"
        );
        text += "accepted at " + a.applied_at + (shifts.length ? " (reference moved: " + shifts.join(", ") + ")" : "");
      } else if (a.status === "refused") {
        text += "refused: " + a.reason;
      } else {
        text += "pending: the watcher applies it at its next commit";
      }
      list.appendChild(el("li", text, "acceptance-" + a.status));
    }
  }

  async function showEvent(id) {
    const e = await getJSON("api/events/" + encodeURIComponent(id));
    state.selected = e.id;
    $("detail").hidden = false;
    $("detail-id").textContent = "#" + e.id + " (" + e.kind + ", " + e.statistic + ")";
    $("detail-when").textContent = e.new_state
      ? "first seen at " + (e.start_time || "row " + e.start)
      : (e.start_time || e.start) + " to " + (e.end_time || e.end) + ", " + e.n_rows + " rows";
    for (const tr of $("events").tBodies[0].rows) {
      tr.classList.toggle("selected", tr.dataset.id === String(e.id));
    }
    showNewState(e);
    blameBars(e);
    showAcks(e);
    signalCharts(e);
  }

  async function acknowledge(event) {
    event.preventDefault();
    if (state.selected === null) return;
    const response = await fetch("api/events/" + state.selected + "/ack", {
      method: "POST",
      credentials: "same-origin",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ who: $("ack-who").value, comment: $("ack-comment").value }),
    });
    const answer = await response.json();
    $("ack-result").textContent = response.ok ? "acknowledged at " + answer.at : answer.error;
    if (response.ok) {
      $("ack-comment").value = "";
      await showEvent(state.selected);
      await loadEvents();
    }
  }

  async function acceptState(event) {
    event.preventDefault();
    if (state.selected === null) return;
    const response = await fetch("api/events/" + state.selected + "/accept", {
      method: "POST",
      credentials: "same-origin",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ who: $("accept-who").value, comment: $("accept-comment").value }),
    });
    const answer = await response.json();
    $("accept-result").textContent = response.ok
      ? "asked at " + answer.at + ": the watcher applies it at its next commit"
      : answer.error;
    if (response.ok) {
      $("accept-comment").value = "";
      await showEvent(state.selected);
      await loadEvents();
    }
  }

  // -- status and live updates ----------------------------------------------------
  function renderCard(card) {
    const box = $("card");
    if (!card) return;
    const meta = card.metadata || {};
    const join = (v) => (Array.isArray(v) ? v.join(", ") : v);
    const items = [
      ["detector", card.kind],
      ["model", card.summary],
      ["model file", card.model],
      ["input", card.input],
      ["variables", join(card.variables)],
      ["training rows", meta.train_rows],
      ["training files", join(meta.train_files)],
      ["training period", meta.training_period || meta.train_period],
      ["excluded", join(meta.excluded_columns)],
      ["limits", card.limits ? JSON.stringify(card.limits) : null],
      ["events by kind", card.events ? JSON.stringify(card.events) : null],
      ["watching since", card.started_at],
    ];
    const dl = document.createElement("dl");
    for (const [key, value] of items) {
      if (value === null || value === undefined || value === "") continue;
      dl.appendChild(el("dt", key));
      dl.appendChild(el("dd", typeof value === "object" ? JSON.stringify(value) : value));
    }
    box.textContent = "";
    box.appendChild(dl);
  }

  async function loadStatus() {
    const s = await getJSON("api/status");
    renderCard(s.card);
    $("rows").textContent = String(s.rows_scored);
    $("updated").textContent = s.updated_at ? "(checkpoint " + s.updated_at + ")" : "";
    const banner = $("banner");
    if (s.open_event) {
      banner.hidden = false;
      banner.textContent =
        "ALARM open since " + (s.open_event.start_time || "row " + s.open_event.start) +
        " (" + s.open_event.statistic + ")";
    } else {
      banner.hidden = true;
      banner.textContent = "";
    }
  }

  function connect() {
    const source = new EventSource("api/stream");
    source.addEventListener("open", () => {
      $("link").textContent = "live";
      $("link").className = "on";
    });
    source.addEventListener("error", () => {
      $("link").textContent = "reconnecting";
      $("link").className = "off";
    });
    source.addEventListener("update", async (message) => {
      const v = JSON.parse(message.data);
      try {
        await loadStatus();
        if (v.last_sample > state.lastRow || v.last_sample < state.lastRow) {
          await loadSamples(v.last_sample < state.lastRow);
        }
        if (
          v.last_event !== state.lastEvent ||
          v.last_ack !== state.lastAck ||
          v.last_acceptance !== state.lastAcceptance
        ) {
          const accepted = v.last_acceptance !== state.lastAcceptance;
          state.lastEvent = v.last_event;
          state.lastAck = v.last_ack;
          state.lastAcceptance = v.last_acceptance;
          await loadEvents();
          if (accepted && state.selected !== null) await showEvent(state.selected);
        }
      } catch (err) {
        $("link").textContent = "error: " + err.message;
      }
    });
  }

  function start() {
    const hint = document.querySelector("#monitor .hint");
    hint.appendChild(document.createTextNode(" "));
    hint.appendChild(el("span", "", "last"));
    hint.lastChild.id = "last-sample";
    $("events").tBodies[0].addEventListener("click", (event) => {
      const tr = event.target.closest("tr");
      if (tr && tr.dataset.id) showEvent(tr.dataset.id);
    });
    $("ack-form").addEventListener("submit", acknowledge);
    $("accept-form").addEventListener("submit", acceptState);
    $("window").addEventListener("change", () => {
      state.windowSeconds = $("window").value;
      state.zoomed = false;
      loadSamples(true);
    });
    $("unzoom").addEventListener("click", () => {
      state.zoomed = false;
      if (state.chart) state.chart.setData(chartData(), true);
    });
    window.addEventListener("resize", () => {
      if (state.chart) state.chart.setSize({ width: width($("chart")), height: 300 });
    });
    loadSamples(true).catch(() => {});
    loadStatus().catch(() => {});
    connect();
  }

  document.addEventListener("DOMContentLoaded", start);
})();

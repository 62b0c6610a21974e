// The operator's page: connect the rig, run a sweep, watch it live, fit and download.
import { api, wsUrl, type Calibration, type Job, type Run, type SensorCal } from "./api";
import { LivePlot } from "./plots";
import "./style.css";

const $ = <T extends HTMLElement = HTMLElement>(id: string): T => {
  const el = document.getElementById(id);
  if (!el) throw new Error(`missing element #${id}`);
  return el as T;
};

const plots = {
  acc: new LivePlot($("plot-acc"), "Accelerometer", "g", ["ax", "ay", "az"]),
  gyro: new LivePlot($("plot-gyro"), "Gyroscope", "deg/s", ["gx", "gy", "gz"]),
  mag: new LivePlot($("plot-mag"), "Magnetometer", "µT", ["mx", "my", "mz"]),
};

let currentJob: Job | null = null;
let selectedRun: string | null = null;
let connected = false;

function setStatus(id: string, text: string, kind: "ok" | "error" | "" = ""): void {
  const el = $(id);
  el.textContent = text;
  el.dataset.kind = kind;
}

function fillSelect(select: HTMLSelectElement, values: string[], selected?: string): void {
  select.replaceChildren(
    ...values.map((v) => {
      const option = new Option(v, v, false, v === selected);
      return option;
    }),
  );
}

// --- rig --------------------------------------------------------------------------------
function showConnected(info: Record<string, unknown> | null): void {
  connected = info !== null;
  const pill = $("rig-status");
  pill.textContent = info ? `${info.kind} rig · ${info.rig}` : "no rig";
  pill.dataset.kind = info ? "ok" : "";
  $("rig-info").textContent = info
    ? `seed ${info.seed}, ${Number(info.sample_rate_hz).toFixed(1)} samples/s, clock × ${info.clock_speed ?? "∞"}`
    : "Not connected.";
  updateButtons();
}

async function connect(): Promise<void> {
  const kind = $<HTMLSelectElement>("rig-kind").value;
  const seed = Number($<HTMLInputElement>("rig-seed").value);
  const speed = Number($<HTMLInputElement>("rig-speed").value);
  try {
    showConnected(await api.connect(kind, seed, speed));
    Object.values(plots).forEach((p) => p.reset());
  } catch (err) {
    setStatus("rig-info", String((err as Error).message), "error");
  }
}

// --- sweep ------------------------------------------------------------------------------
function updateButtons(): void {
  const state = currentJob?.state;
  const active = state !== undefined && ["queued", "running", "paused", "fault", "waiting_remount"].includes(state);
  $<HTMLButtonElement>("start").disabled = !connected || active;
  $<HTMLButtonElement>("pause").disabled = state !== "running";
  $<HTMLButtonElement>("resume").disabled = state !== "paused" && state !== "fault";
  $<HTMLButtonElement>("abort").disabled = !active;
  $<HTMLButtonElement>("fit").disabled = selectedRun === null;
}

function showJob(job: Job): void {
  currentJob = job;
  const bar = $<HTMLProgressElement>("progress");
  bar.max = Math.max(1, job.poses_total);
  bar.value = job.poses_done;
  let text = `${job.state} · pose ${job.poses_done} / ${job.poses_total}`;
  if (job.state === "fault" && job.fault) text = `paused by a fault: ${job.fault} (fix it, then Resume)`;
  if (job.exit_status) text = `${job.exit_status}: ${job.reason} (${job.poses_done} / ${job.poses_total} poses)`;
  const kind = job.exit_status === "failed" || job.state === "fault" ? "error" : job.exit_status ? "ok" : "";
  setStatus("sweep-status", text, kind);
  const remount = $("remount");
  remount.hidden = job.remount === null;
  if (job.remount) $("remount-text").textContent = job.remount.instruction;
  updateButtons();
}

async function refreshJob(): Promise<void> {
  if (!currentJob) return;
  try {
    const job = await api.sweep(currentJob.id);
    const finished = job.exit_status !== null && currentJob.exit_status === null;
    showJob(job);
    if (finished) {
      selectedRun = job.run_id;
      await refreshRuns();
    }
  } catch (err) {
    setStatus("sweep-status", String((err as Error).message), "error");
  }
}

async function startSweep(): Promise<void> {
  try {
    const plan = $<HTMLSelectElement>("plan").value;
    const mounts = Number($<HTMLInputElement>("mounts").value);
    showJob(await api.startSweep(plan, mounts));
  } catch (err) {
    setStatus("sweep-status", String((err as Error).message), "error");
  }
}

async function steer(action: (id: string) => Promise<Job>): Promise<void> {
  if (!currentJob) return;
  try {
    showJob(await action(currentJob.id));
  } catch (err) {
    setStatus("sweep-status", String((err as Error).message), "error");
  }
}

// --- runs and fits ----------------------------------------------------------------------
async function refreshRuns(): Promise<void> {
  const runs: Run[] = await api.runs();
  const body = $("runs").querySelector("tbody")!;
  body.replaceChildren(
    ...runs.map((run) => {
      const row = document.createElement("tr");
      row.dataset.run = run.id;
      row.className = run.id === selectedRun ? "selected" : "";
      for (const text of [run.id, run.status, `${run.poses_done}/${run.poses_total}`]) {
        const cell = document.createElement("td");
        cell.textContent = text;
        row.append(cell);
      }
      row.addEventListener("click", () => selectRun(run.id));
      return row;
    }),
  );
  if (selectedRun) selectRun(selectedRun);
}

function selectRun(id: string): void {
  selectedRun = id;
  $("runs").querySelectorAll("tr[data-run]").forEach((tr) => {
    tr.classList.toggle("selected", (tr as HTMLElement).dataset.run === id);
  });
  const csv = $<HTMLAnchorElement>("download-csv");
  csv.href = `/api/runs/${id}/csv`;
  csv.download = `${id}.csv`;
  csv.hidden = false;
  updateButtons();
}

const fmt = (v: number, digits = 4): string => v.toFixed(digits);

function valueWithStd(v: number, s: number | undefined): string {
  return s === undefined || s === 0 ? fmt(v) : `${fmt(v)}<span class="std"> ± ${s.toPrecision(2)}</span>`;
}

function sensorTable(name: string, cal: SensorCal): string {
  const axes = ["x", "y", "z"];
  const rows = axes
    .map(
      (axis, i) =>
        `<tr><th>${axis}</th><td>${valueWithStd(cal.bias[i], cal.bias_std?.[i])}</td>` +
        cal.matrix[i].map((v, j) => `<td>${valueWithStd(v, cal.matrix_std?.[i][j])}</td>`).join("") +
        "</tr>",
    )
    .join("");
  return `<table class="params"><caption>${name} (${cal.unit}): calibrated = M (raw − b)</caption>
    <thead><tr><th></th><th>b</th><th>M[·,x]</th><th>M[·,y]</th><th>M[·,z]</th></tr></thead><tbody>${rows}</tbody></table>`;
}

function qualityBadges(cal: Calibration): string {
  const quality = cal.report?.quality;
  if (!quality) return "";
  return Object.entries(quality)
    .map(([sensor, q]) => {
      const checks = Object.entries(q.checks)
        .map(([name, c]) => `<li class="${c.pass ? "pass" : "fail"}">${name.replaceAll("_", " ")}: ${c.value} (limit ${c.limit})</li>`)
        .join("");
      return `<div class="gate ${q.pass ? "pass" : "fail"}" data-sensor="${sensor}"><strong>${sensor}: ${q.pass ? "PASS" : "FAIL"}</strong><ul>${checks}</ul></div>`;
    })
    .join("");
}

function showCalibration(cal: Calibration): void {
  const report = cal.report;
  const notes = report?.notes.map((n) => `<li>${n}</li>`).join("") ?? "";
  const residuals = report
    ? `<p>Residuals over ${report.poses} poses: accelerometer norm ${fmt(report.accelerometer_norm_residual_mg_rms, 2)} mg RMS` +
      (report.magnetometer_norm_residual_uT_rms !== undefined
        ? `, magnetometer ${fmt(report.magnetometer_norm_residual_uT_rms, 3)} µT RMS; field ${fmt(report.field_magnitude_uT ?? 0, 2)} µT`
        : "") +
      ".</p>"
    : "";
  $("fit-result").innerHTML =
    `<div class="gates">${qualityBadges(cal)}</div>` +
    sensorTable("Accelerometer", cal.accelerometer) +
    sensorTable("Gyroscope", cal.gyroscope) +
    sensorTable("Magnetometer", cal.magnetometer) +
    residuals +
    (notes ? `<ul class="notes">${notes}</ul>` : "");
}

async function fitSelected(): Promise<void> {
  if (!selectedRun) return;
  const method = $<HTMLSelectElement>("method").value;
  setStatus("fit-status", `fitting ${selectedRun} (${method})…`);
  try {
    const result = await api.fit(selectedRun, method);
    setStatus("fit-status", `calibration ${result.id} (${result.method})`, "ok");
    showCalibration(result.calibration);
    const downloads: [string, string, string][] = [
      ["download-json", `/api/calibrations/${result.id}`, `${result.id}.json`],
      ["download-header", `/api/calibrations/${result.id}/export?format=c-header`, `${result.id}.h`],
      ["download-imucal", `/api/calibrations/${result.id}/export?format=imucal`, `${result.id}.imucal.json`],
    ];
    const activate = $<HTMLButtonElement>("activate-live");
    activate.hidden = false;
    activate.onclick = () => void api.activate(result.id).catch((err: Error) => setStatus("fit-status", err.message, "error"));
    for (const [id, href, name] of downloads) {
      const link = $<HTMLAnchorElement>(id);
      link.href = href;
      link.download = name;
      link.hidden = false;
    }
  } catch (err) {
    setStatus("fit-status", String((err as Error).message), "error");
  }
}

// --- live streams -----------------------------------------------------------------------
function openSocket(path: string, onMessage: (data: unknown) => void): void {
  const ws = new WebSocket(wsUrl(path));
  ws.onmessage = (event) => onMessage(JSON.parse(event.data as string));
  ws.onclose = () => setTimeout(() => openSocket(path, onMessage), 1000);
}

interface LiveBatch {
  samples: number[][];
  q: [number, number] | null;
  skipped: number;
  calibration?: string;
  calibrated?: number[][];
  fused?: { wxyz?: number[]; error_deg?: number; note?: string | null };
}

let drawPending = false;
let received = 0;
function onLive(batch: LiveBatch): void {
  $("live-mode").textContent = batch.calibration ? `(calibrated, ${batch.calibration})` : "(raw)";
  batch.samples.forEach((s, k) => {
    const last = plots.acc.lastTime;
    if (last !== undefined && s[0] < last) Object.values(plots).forEach((p) => p.reset());
    const v = batch.calibrated ? batch.calibrated[k] : s.slice(1);
    plots.acc.push(s[0], [v[0], v[1], v[2]]);
    plots.gyro.push(s[0], [v[3], v[4], v[5]]);
    plots.mag.push(s[0], [v[6], v[7], v[8]]);
  });
  received += batch.samples.length;
  if (batch.q) $("q-readout").textContent = `q1 = ${batch.q[0].toFixed(1)}°, q2 = ${batch.q[1].toFixed(1)}°`;
  const fused = batch.fused;
  $("fused-readout").textContent = !fused
    ? ""
    : fused.error_deg !== undefined
      ? `· fused orientation ${fused.error_deg.toFixed(2)}° from the rig's`
      : `· ${fused.note ?? "fused orientation shown"}`;
  if (!drawPending) {
    drawPending = true;
    requestAnimationFrame(() => {
      drawPending = false;
      Object.values(plots).forEach((p) => p.redraw());
    });
  }
}

function onDocument(doc: { kind: string; run_id: string }): void {
  if (currentJob && doc.run_id === currentJob.id) void refreshJob();
}

// --- start-up ---------------------------------------------------------------------------
async function init(): Promise<void> {
  const [rigs, plans, methods, viz] = await Promise.all([api.rigs(), api.plans(), api.methods(), api.viz()]);
  fillSelect($<HTMLSelectElement>("rig-kind"), Object.keys(rigs.kinds));
  fillSelect($<HTMLSelectElement>("plan"), Object.keys(plans), "quick");
  fillSelect($<HTMLSelectElement>("method"), methods, methods[0]);
  const describePlan = () => {
    const p = plans[$<HTMLSelectElement>("plan").value];
    $("plan-info").textContent = p ? `${p.poses} poses per mount, ${p.samples_per_pose} samples each, settle ${p.settle_s} s` : "";
  };
  $("plan").addEventListener("change", describePlan);
  describePlan();
  if (viz.port !== null) $<HTMLIFrameElement>("viser").src = `${location.protocol}//${location.hostname}:${viz.port}/`;
  showConnected(rigs.connected);

  $("connect").addEventListener("click", () => void connect());
  $("start").addEventListener("click", () => void startSweep());
  $("pause").addEventListener("click", () => void steer(api.pause));
  $("resume").addEventListener("click", () => void steer(api.resume));
  $("abort").addEventListener("click", () => void steer(api.abort));
  $("remounted").addEventListener("click", () => void steer(api.remounted));
  $("fit").addEventListener("click", () => void fitSelected());

  openSocket("/ws/live?max_hz=100", (d) => onLive(d as LiveBatch));
  openSocket("/ws/documents", (d) => onDocument(d as { kind: string; run_id: string }));
  setInterval(() => {
    $("live-rate").textContent = `${received} samples/s shown`;
    received = 0;
  }, 1000);
  setInterval(() => void refreshJob(), 1000);
  await refreshRuns();
  document.body.dataset.ready = "true";
}

void init();

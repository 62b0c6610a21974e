// Results page: runs, fits (seed vs full side by side, truth where simulated), per-pose plots,
// downloads.
import { api, type BagImport, type Calibration, type CalibrationRow, type Diagnostics, type QualityCheck, type Run, type SensorCal, type Truth } from "../api";
import { fillFitWith, jointFit } from "./fit-with";
import { initNoisePanel, noiseRun } from "./noise";
import { biasAt, initThermalPanel, showThermal } from "./thermal";
import { $, el, errorText, fillSelect, fillTable, fmt, Latest, setLink, setStatus } from "../dom";
import { LineChart, ScatterChart } from "../plots";
import { shared } from "../state";

let runs: Run[] = [];
let selectedRun: string | null = null;
let calibrations: CalibrationRow[] = [];
const truthCache = new Map<string, Truth>();
let charts: {
  magXY: ScatterChart;
  magXZ: ScatterChart;
  magYZ: ScatterChart;
  norm: LineChart;
  gyro: LineChart;
  coverage: ScatterChart;
};

const SENSORS = [
  ["accelerometer", "Accelerometer"],
  ["gyroscope", "Gyroscope"],
  ["magnetometer", "Magnetometer"],
] as const;

function valueWithStd(v: number, s: number | undefined): (Node | string)[] {
  return s === undefined || s === 0 ? [fmt(v)] : [fmt(v), el("span", { className: "std" }, ` ± ${s.toPrecision(2)}`)];
}

function sensorTable(name: string, cal: SensorCal, truth?: SensorCal): HTMLTableElement {
  // the truth's bias where the fit put its own: at the fit's reference temperature
  const trueBias = truth && cal.thermal ? biasAt(truth, cal.thermal.t_ref_c) : truth?.bias;
  const rows = ["x", "y", "z"].map((axis, i) => {
    const tr = el("tr", null, el("th", null, axis), el("td", null, ...valueWithStd(cal.bias[i], cal.bias_std?.[i])));
    if (truth && trueBias) {
      const err = cal.bias[i] - trueBias[i];
      const sigma = cal.bias_std?.[i];
      const z = sigma ? Math.abs(err) / sigma : null;
      const zText = z !== null ? [" ", el("span", { className: "std" }, `(${z.toFixed(1)}σ)`)] : [];
      tr.append(el("td", { className: z !== null && z > 3 ? "fail-text" : "" }, fmt(trueBias[i]), ...zText));
    }
    tr.append(...cal.matrix[i].map((v, j) => el("td", null, ...valueWithStd(v, cal.matrix_std?.[i][j]))));
    return tr;
  });
  const at = cal.thermal ? ` at ${cal.thermal.t_ref_c.toFixed(1)} °C` : "";
  const heads = ["", "b", ...(truth ? ["true b"] : []), "M[·,x]", "M[·,y]", "M[·,z]"].map((h) => el("th", null, h));
  return el("table", { className: "params" }, el("caption", null, `${name} (${cal.unit}${at})`), el("thead", null, el("tr", null, ...heads)), el("tbody", null, ...rows));
}

function isCheck(c: unknown): c is QualityCheck {
  return typeof c === "object" && c !== null && "value" in c && typeof c.value === "number" && "limit" in c && typeof c.limit === "number" && "pass" in c && typeof c.pass === "boolean";
}

function qualityBadges(cal: Calibration): HTMLElement[] {
  const quality = cal.report?.quality;
  if (!quality) return [];
  return SENSORS.flatMap(([sensor]) => {
    const q = quality[sensor];
    if (!q) return [];
    const checks = Object.entries(q.checks).flatMap(([name, c]) =>
      isCheck(c) ? [el("li", { className: c.pass ? "pass" : "fail" }, `${name.replaceAll("_", " ")}: ${c.value} (limit ${c.limit})`)] : [],
    );
    // the gyroscope's gate: how many moves it integrated, against the rig or gravity
    const moves = typeof q.moves === "number" ? ` (${q.moves} moves vs the ${q.reference === "gravity" ? "gravity" : "rig"})` : "";
    const title = el("strong", null, `${sensor}: ${q.pass ? "PASS" : "FAIL"}${moves}`);
    return [el("div", { className: `gate ${q.pass ? "pass" : "fail"}`, data: { sensor } }, title, el("ul", null, ...checks))];
  });
}

function calibrationColumn(title: string, cal: Calibration, truth?: Truth): HTMLElement {
  const report = cal.report;
  const mountings = ((report as Record<string, unknown> | null | undefined)?.mountings as string[] | undefined) ?? [];
  const notes = [...mountings, ...(report?.notes ?? [])].map((n) => el("li", null, n));
  const accMg = report?.accelerometer_norm_residual_mg_rms;
  const magUt = report?.magnetometer_norm_residual_uT_rms;
  const column = el("div", { className: "cal-column" }, el("h3", null, title), el("div", { className: "gates" }, ...qualityBadges(cal)));
  column.append(...SENSORS.map(([key, name]) => sensorTable(name, cal[key], truth?.calibration[key])));
  if (report && accMg != null) {
    const mag = magUt != null ? `, magnetometer ${fmt(magUt, 3)} µT RMS; field ${fmt(report.field_magnitude_uT ?? 0, 2)} µT` : "";
    column.append(el("p", null, `Residuals over ${report.poses} poses: accelerometer norm ${fmt(accMg, 2)} mg RMS${mag}.`));
  }
  if (notes.length) column.append(el("ul", { className: "notes" }, ...notes));
  return column;
}

async function truthOf(runId: string): Promise<Truth | undefined> {
  const run = runs.find((r) => r.id === runId);
  if (!run?.has_truth) return undefined;
  if (!truthCache.has(runId)) truthCache.set(runId, await api.truth(runId));
  return truthCache.get(runId);
}

const runRequests = new Latest();
const calibrationRequests = new Latest();

async function showCalibration(): Promise<void> {
  const id = $<HTMLSelectElement>("cal-select").value;
  const compareId = $<HTMLSelectElement>("cal-compare").value;
  if (!id || !selectedRun) return;
  $("panel-calibration").hidden = false;
  setLink("download-json", `/api/calibrations/${id}`, `${id}.json`);
  setLink("download-header", `/api/calibrations/${id}/export?format=c-header`, `${id}.h`);
  setLink("download-imucal", `/api/calibrations/${id}/export?format=imucal`, `${id}.imucal.json`);
  setLink("download-px4", `/api/calibrations/${id}/export?format=px4-params`, `${id}.params`);
  setLink("download-mcap", `/api/runs/${selectedRun}/mcap?calibration=${encodeURIComponent(id)}`, `${selectedRun}.mcap`);
  const newest = calibrationRequests.begin();
  try {
    const truth = await truthOf(selectedRun);
    const cal = await api.calibration(id);
    const other = compareId ? await api.calibration(compareId) : null;
    if (!newest()) return; // another calibration was chosen meanwhile
    $("download-px4").hidden = cal.accelerometer.thermal == null && cal.gyroscope.thermal == null;
    const columns = [calibrationColumn(`${cal.method ?? ""} · ${id}`, cal, truth)];
    if (compareId && other) {
      columns.push(calibrationColumn(`${other.method ?? ""} · ${compareId}`, other, truth));
    }
    if (truth) {
      const note = "“true b”: the simulator's bias, with the fitted bias's error in its own σ (red past 3σ). The matrices are in each method's own frame, so only the biases compare directly.";
      columns.push(el("p", { className: "hint cal-note" }, note));
    }
    $("fit-result").replaceChildren(...columns);
    $("fit-result").classList.toggle("two", Boolean(compareId));
    showThermal(cal);
    await showDiagnostics(id, newest);
  } catch (err) {
    setStatus("fit-status", errorText(err), "error");
  }
}

function column(rows: number[][], k: number): number[] {
  return rows.map((r) => r[k]);
}

async function showDiagnostics(id: string, newest: () => boolean): Promise<void> {
  const d: Diagnostics = await api.diagnostics(id);
  if (!newest()) return;
  $("panel-diagnostics").hidden = false;
  const index = d.poses.map((_, i) => i);
  const share = (100 * d.coverage.share_of_sphere).toFixed(0);
  $("diag-summary").textContent = `${d.poses.length} poses; gravity directions cover ${share} % of the sphere (within ${d.coverage.radius_deg}°)`;
  if (d.mag_raw_uT && d.mag_cal_uT) {
    const all = [...d.mag_raw_uT.flat(), ...d.mag_cal_uT.flat()];
    const lim = Math.max(...all.map(Math.abs)) * 1.05;
    const range: [number, number] = [-lim, lim];
    const pairs: [ScatterChart, number, number][] = [
      [charts.magXY, 0, 1],
      [charts.magXZ, 0, 2],
      [charts.magYZ, 1, 2],
    ];
    for (const [chart, a, b] of pairs) {
      chart.show(
        [
          { label: "raw", x: column(d.mag_raw_uT, a), y: column(d.mag_raw_uT, b), color: "#d9480f" },
          { label: "calibrated", x: column(d.mag_cal_uT, a), y: column(d.mag_cal_uT, b), color: "#1971c2" },
        ],
        range,
      );
    }
  }
  const normSeries = [{ label: "accelerometer |a| − 1 g (mg)", values: d.acc_norm_residual_mg }];
  if (d.mag_norm_residual_uT) normSeries.push({ label: "magnetometer |m| − field (µT × 10)", values: d.mag_norm_residual_uT.map((v) => v * 10) });
  charts.norm.show(index, normSeries);
  const [raw, cal] = [d.gyro_raw_dps, d.gyro_cal_dps];
  $("plot-gyro-bias").hidden = raw === null || cal === null;
  if (raw !== null && cal !== null) {
    charts.gyro.show(index, [
      { label: "raw x", values: column(raw, 0), color: "#d9480f" },
      { label: "raw y", values: column(raw, 1), color: "#2f9e44" },
      { label: "raw z", values: column(raw, 2), color: "#1971c2" },
      { label: "calibrated |ω|", values: cal.map((g) => Math.hypot(g[0], g[1], g[2])), color: "#868e96", dash: [4, 3] },
    ]);
  }
  const azimuth = d.gravity_direction.map((u) => (Math.atan2(u[1], u[0]) * 180) / Math.PI);
  const elevation = d.gravity_direction.map((u) => (Math.asin(Math.max(-1, Math.min(1, u[2]))) * 180) / Math.PI);
  // a margin past ±180° and ±90°, so the poles and the seam are not on the frame's edge
  charts.coverage.show([{ label: "gravity direction in the sensor frame", x: azimuth, y: elevation, color: "#ae3ec9" }], [-195, 195], false, [-100, 100]);
}

async function selectRun(id: string, selectCal?: string, compare?: string): Promise<void> {
  selectedRun = id;
  noiseRun(id, runs.find((r) => r.id === id)?.plan?.hold_s != null);
  fillFitWith(runs, id);
  $("runs").querySelectorAll("tr[data-key]").forEach((tr) => tr.classList.toggle("selected", (tr as HTMLElement).dataset.key === id));
  setLink("download-csv", `/api/runs/${id}/csv`, `${id}.csv`);
  setLink("download-mcap", `/api/runs/${id}/mcap`, `${id}.mcap`);
  $<HTMLButtonElement>("fit").disabled = false;
  $<HTMLButtonElement>("fit-compare").disabled = false;
  const newest = runRequests.begin();
  const answer = await api.calibrations(id);
  if (!newest()) return; // another run was chosen meanwhile
  calibrations = answer;
  const options: [string, string][] = calibrations.map((c) => [c.id, `${c.method} · ${c.id}`]);
  fillSelect($<HTMLSelectElement>("cal-select"), options, selectCal);
  fillSelect($<HTMLSelectElement>("cal-compare"), [["", "—"], ...options], compare ?? "");
  if (calibrations.length) await showCalibration();
  else {
    $("panel-calibration").hidden = true;
    $("panel-diagnostics").hidden = true;
  }
}

/** The rig and device filters' choices, from every stored run; the choice is kept. */
function fillFilter(id: string, values: (string | null)[], all: string): void {
  const select = $<HTMLSelectElement>(id);
  const kept = select.value;
  const seen = [...new Set(values.filter((v): v is string => Boolean(v)))].sort();
  fillSelect(select, [["", all], ...seen.map((v): [string, string] => [v, v])], seen.includes(kept) ? kept : "");
}

function statusText(r: Run): string {
  return r.stale ? `${r.status} (its server has gone)` : r.status;
}

export async function refreshRuns(select?: string): Promise<void> {
  const every = await api.runs();
  fillFilter("runs-rig", every.map((r) => r.rig_name), "every rig");
  fillFilter("runs-device", every.map((r) => r.device_id), "every device");
  const rig = $<HTMLSelectElement>("runs-rig").value;
  const device = $<HTMLSelectElement>("runs-device").value;
  runs = rig || device ? await api.runs({ rig, device }) : every;
  const counts = new Map<string, number>();
  for (const c of await api.calibrations()) counts.set(c.run_id, (counts.get(c.run_id) ?? 0) + 1);
  if (select) selectedRun = select;
  fillTable(
    $<HTMLTableElement>("runs"),
    runs.map((r) => ({
      key: r.id,
      cells: [r.id, r.rig_name ?? "—", r.device_id ?? "—", statusText(r), `${r.poses_done}/${r.poses_total}`, String(counts.get(r.id) ?? 0)],
      selected: r.id === selectedRun,
    })),
    (key) => void selectRun(key),
  );
  if (select) await selectRun(select);
}

async function fitRun(methods: string[]): Promise<void> {
  if (!selectedRun) return;
  const run = selectedRun;
  setStatus("fit-status", `fitting ${run} (${methods.join(", ")})…`);
  try {
    const ids: string[] = [];
    const joint = jointFit();
    for (const method of methods) ids.push((await api.fit(run, method, joint)).id);
    setStatus("fit-status", `calibration ${ids.join(", ")}`, "ok");
    await refreshRuns();
    await selectRun(run, ids[ids.length - 1], ids.length > 1 ? ids[0] : undefined);
  } catch (err) {
    setStatus("fit-status", errorText(err), "error");
  }
}

const IMPORT_POLL_MS = 500;

/** The import job followed to its end, its progress shown; Cancel stops it. */
async function awaitImport(job: BagImport): Promise<BagImport> {
  const cancel = $<HTMLButtonElement>("cancel-import");
  cancel.hidden = false;
  cancel.onclick = () => void api.cancelJob(job.id).catch((err: Error) => setStatus("fit-status", errorText(err), "error"));
  try {
    while (job.status === "queued" || job.status === "running") {
      const phase = job.status === "queued" ? "waiting for another import" : job.phase;
      setStatus("fit-status", `importing ${job.filename}… ${job.progress.done}% (${phase})`);
      await new Promise((resolve) => setTimeout(resolve, IMPORT_POLL_MS));
      job = await api.bagImport(job.id);
    }
    return job;
  } finally {
    cancel.hidden = true;
    cancel.onclick = null;
  }
}

/** A ROS bag (a ROS 1 .bag or a zipped ROS 2 bag folder) imported as a new run: the upload
 *  streams to the server, which imports it as a job. */
async function importBag(input: HTMLInputElement): Promise<void> {
  const file = input.files?.[0];
  input.value = "";
  if (!file) return;
  setStatus("fit-status", `uploading ${file.name}…`);
  try {
    const response = await fetch(`/api/runs/rosbag?filename=${encodeURIComponent(file.name)}`, { method: "POST", body: file });
    const data = await response.json();
    if (!response.ok) throw new Error(`${response.status}: ${typeof data.detail === "string" ? data.detail : JSON.stringify(data.detail)}`);
    const job = await awaitImport(data as BagImport);
    if (job.status !== "completed" || !job.run_id) throw new Error(job.error ?? `the import of ${file.name} was ${job.status}`);
    setStatus("fit-status", `${file.name} imported as run ${job.run_id}`, "ok");
    await refreshRuns(job.run_id);
  } catch (err) {
    setStatus("fit-status", errorText(err), "error");
  }
}

export function initResultsPage(methods: string[]): void {
  initNoisePanel();
  initThermalPanel();
  charts = {
    magXY: new ScatterChart($("plot-mag-xy"), "Magnetometer x–y (µT)", "x", "y"),
    magXZ: new ScatterChart($("plot-mag-xz"), "x–z", "x", "z"),
    magYZ: new ScatterChart($("plot-mag-yz"), "y–z", "y", "z"),
    norm: new LineChart($("plot-norm"), "Norm residual per pose", "pose (visiting order)", "mg · 0.1 µT"),
    gyro: new LineChart($("plot-gyro-bias"), "Gyroscope at rest per pose: the bias (raw) and what is left (calibrated)", "pose", "deg/s"),
    coverage: new ScatterChart($("plot-coverage"), "Coverage: gravity directions visited", "azimuth (°)", "elevation (°)", false, 460),
  };
  fillSelect($<HTMLSelectElement>("method"), methods.map((m) => [m, m]), methods[0]);
  for (const id of ["runs-rig", "runs-device"]) $(id).addEventListener("change", () => void refreshRuns());
  $("fit").addEventListener("click", () => void fitRun([$<HTMLSelectElement>("method").value]));
  $("fit-compare").addEventListener("click", () => void fitRun(["seed", "full"]));
  $("import-bag").addEventListener("change", (e) => void importBag(e.target as HTMLInputElement));
  $("cal-select").addEventListener("change", () => void showCalibration());
  $("cal-compare").addEventListener("change", () => void showCalibration());
  $("activate-live").addEventListener("click", () => {
    const id = $<HTMLSelectElement>("cal-select").value;
    void api
      .activate(id)
      .then(() => setStatus("fit-status", `the live view now applies ${id}`, "ok"))
      .catch((err: Error) => setStatus("fit-status", err.message, "error"));
  });
  shared.on("runs", () => void refreshRuns(shared.job?.run_id));
}

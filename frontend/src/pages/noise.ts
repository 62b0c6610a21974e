// Results page, "Noise": a static hold's Allan deviation, its fitted noise terms and the
// datasheet's white noise, per axis; Kalibr's imu.yaml to download.
import { api, type NoiseJob, type NoiseReport } from "../api";
import { $, errorText, fillTable, setLink, setStatus } from "../dom";
import { LineChart, type LineSeries } from "../plots";

const SENSORS = ["gyroscope", "accelerometer"] as const;
let charts: Record<(typeof SENSORS)[number], LineChart>;
let runFor: string | null = null;

function fitted(axis: NoiseReport["sensors"][string]["axes"][string], tau: number[]): number[] {
  const ramp = axis.rate_ramp_per_s;
  const floor = ((2 * Math.log(2)) / Math.PI) * (axis.bias_instability ?? 0) ** 2;
  return tau.map((t) =>
    Math.sqrt(axis.white_noise_density ** 2 / t + floor + ((axis.random_walk ?? 0) ** 2 * t) / 3 + (ramp ** 2 * t * t) / 2),
  );
}

function show(report: NoiseReport): void {
  const rows: { key: string; cells: string[] }[] = [];
  for (const [sensor, noise] of Object.entries(report.sensors)) {
    for (const [axis, a] of Object.entries(noise.axes)) {
      // not determined: the largest walk the capture allows, and the capture that would show it
      const upper = a.random_walk_upper ?? NaN;
      const needed = a.capture_needed_s ?? NaN;
      const bound = Number.isFinite(upper) ? ` (≤ ${upper.toExponential(1)} ${noise.unit}/√s; ${(needed / 3600).toFixed(1)} h would show that)` : "";
      const walk = a.random_walk_determined ? `${a.random_walk.toExponential(2)} ± ${(a.random_walk_std ?? 0).toExponential(1)} ${noise.unit}/√s` : `not determined${bound}`;
      rows.push({
        key: `${sensor}-${axis}`,
        cells: [
          sensor,
          axis,
          `${a.white_noise_density.toExponential(3)} ± ${(a.white_noise_density_std ?? 0).toExponential(1)} ${noise.unit}/√Hz`,
          a.bias_instability ? `${a.bias_instability.toExponential(2)} ${noise.unit} (${(a.bias_instability_tau_s ?? 0).toFixed(0)} s)` : "none seen",
          walk,
        ],
      });
    }
  }
  fillTable($<HTMLTableElement>("noise-table"), rows);
  for (const sensor of SENSORS) {
    const noise = report.sensors[sensor];
    if (!noise) continue;
    const tau = noise.allan[0].tau_s;
    const series: LineSeries[] = [];
    const axes = Object.entries(noise.axes);
    noise.allan.forEach((curve, i) => series.push({ label: `${"xyz"[i]} measured`, values: curve.adev }));
    axes.forEach(([name, a]) => series.push({ label: `${name} fitted`, values: fitted(a, tau), dash: [4, 4], points: false }));
    const datasheet = report.datasheet[sensor];
    if (datasheet !== undefined) series.push({ label: "datasheet white noise", values: tau.map((t) => datasheet / Math.sqrt(t)), dash: [2, 6], color: "#868e96", points: false });
    charts[sensor].show(tau, series);
  }
  const words = report.warnings.length ? ` — ${report.warnings.join("; ")}` : "";
  setStatus("noise-status", `${(report.duration_s / 3600).toFixed(2)} h at ${report.rate_hz.toFixed(2)} Hz, ${report.samples} samples${words}`, report.warnings.length ? "" : "ok");
}

const NOISE_POLL_MS = 500;

/** The analysis runs as a job on the server (an hours-long hold takes a while to load). */
async function awaitNoise(job: NoiseJob): Promise<NoiseReport> {
  while (job.status === "queued" || job.status === "running") {
    setStatus("noise-status", `analysing ${job.run_id}… (${job.phase})`);
    await new Promise((resolve) => setTimeout(resolve, NOISE_POLL_MS));
    job = await api.noiseJob(job.id);
  }
  if (job.status !== "completed" || !job.report) throw new Error(job.error ?? `the noise analysis was ${job.status}`);
  return job.report;
}

async function analyse(): Promise<void> {
  const run = runFor;
  if (!run) return;
  setStatus("noise-status", `analysing ${run}…`);
  try {
    show(await awaitNoise(await api.startNoise(run)));
    setLink("download-imu-yaml", `/api/runs/${run}/noise/imu.yaml`, `${run}-imu.yaml`);
  } catch (err) {
    setStatus("noise-status", errorText(err), "error");
  }
}

/** The run the Results page selected: the noise panel works on it, if it is a static hold
 *  (a grid sweep moves between its poses: no noise capture). */
export function noiseRun(id: string, hold: boolean): void {
  runFor = id;
  $<HTMLButtonElement>("noise-analyse").disabled = !hold;
  $("noise-analyse").title = hold ? "" : "a sweep moves between its poses: record a static hold (plan \"static\") for the noise";
  $("download-imu-yaml").hidden = true;
}

export function initNoisePanel(): void {
  charts = {
    gyroscope: new LineChart($("plot-allan-gyroscope"), "Gyroscope: Allan deviation", "τ (s)", "°/s", { logX: true, logY: true, height: 260 }),
    accelerometer: new LineChart($("plot-allan-accelerometer"), "Accelerometer: Allan deviation", "τ (s)", "g", { logX: true, logY: true, height: 260 }),
  };
  $("noise-analyse").addEventListener("click", () => void analyse());
}

// Live page: acc / gyro / mag over a time window, raw or calibrated, and the fused orientation.
import { $ } from "../dom";
import { LivePlot } from "../plots";

interface LiveBatch {
  samples: number[][];
  q: [number, number] | null;
  skipped: number;
  calibration?: string;
  calibrated?: number[][];
  temp_c?: number;
  fused?: { wxyz?: number[]; error_deg?: number; sigma_deg?: number | null; filter?: string; note?: string | null };
}

let plots: Record<"acc" | "gyro" | "mag", LivePlot>;
let drawPending = false;
let received = 0;

export function resetLive(): void {
  Object.values(plots).forEach((p) => p.reset());
}

export function onLive(batch: LiveBatch): void {
  $("live-mode").textContent = batch.calibration ? `(calibrated, ${batch.calibration})` : "(raw)";
  batch.samples.forEach((s, k) => {
    const last = plots.acc.lastTime;
    if (last !== undefined && s[0] < last) resetLive();
    const v = batch.calibrated ? batch.calibrated[k] : s.slice(1);
    plots.acc.push(s[0], [v[0], v[1], v[2]]);
    plots.gyro.push(s[0], [v[3], v[4], v[5]]);
    plots.mag.push(s[0], [v[6], v[7], v[8]]);
  });
  received += batch.samples.length;
  const q = batch.q ? `q1 = ${batch.q[0].toFixed(1)}°, q2 = ${batch.q[1].toFixed(1)}°` : "";
  $("q-readout").textContent = q;
  $("temp-readout").textContent = batch.temp_c !== undefined ? `· IMU ${batch.temp_c.toFixed(1)} °C` : "";
  $("view-caption").textContent = q;
  const fused = batch.fused;
  const sigma = fused?.sigma_deg != null ? ` (${fused.filter} 1σ ${fused.sigma_deg.toFixed(2)}°)` : "";
  $("fused-readout").textContent = !fused
    ? ""
    : fused.error_deg !== undefined
      ? `· fused orientation ${fused.error_deg.toFixed(2)}° from the rig's${sigma}`
      : `· ${fused.note ?? "fused orientation shown"}${sigma}`;
  if (!drawPending && document.body.dataset.page === "live") {
    drawPending = true;
    requestAnimationFrame(() => {
      drawPending = false;
      Object.values(plots).forEach((p) => p.redraw());
    });
  }
}

export function initLivePage(): void {
  plots = {
    acc: new LivePlot($("plot-acc"), "Accelerometer", "g", ["ax", "ay", "az"]),
    gyro: new LivePlot($("plot-gyro"), "Gyroscope", "deg/s", ["gx", "gy", "gz"]),
    mag: new LivePlot($("plot-mag"), "Magnetometer", "µT", ["mx", "my", "mz"]),
  };
  $("live-window").addEventListener("change", () => {
    const seconds = Number($<HTMLSelectElement>("live-window").value);
    Object.values(plots).forEach((p) => (p.windowS = seconds));
  });
  setInterval(() => {
    $("live-rate").textContent = `${received} samples/s shown`;
    received = 0;
  }, 1000);
}

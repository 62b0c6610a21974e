// Live page: acc / gyro / mag over a time window, raw or calibrated, and the fused orientation.
import { $ } from "../dom";
import type { Fused, FusionFlags, LiveBatch } from "../messages";
import { LivePlot } from "../plots";

const FLAG_WORDS: [keyof FusionFlags, string][] = [
  ["rest", "at rest"],
  ["gravity_used", "gravity used"],
  ["field_used", "field used"],
  ["field_disturbed", "field disturbed: heading held by the gyroscope"],
  ["heading_free", "heading free (no magnetometer)"],
];

const deg = (rad: number) => (rad * 180) / Math.PI;

/** Roll, pitch and yaw (ZYX, degrees) of R_world_imu, its σ split into inclination and
 * heading, and what the filter used for this sample: the hand-held view's words. */
export function fusedDetail(fused: Fused): string {
  if (!("wxyz" in fused)) return "";
  const [w, x, y, z] = fused.wxyz;
  const roll = deg(Math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)));
  const pitch = deg(Math.asin(Math.max(-1, Math.min(1, 2 * (w * y - z * x)))));
  const yaw = deg(Math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)));
  const parts = [`roll ${roll.toFixed(1)}°, pitch ${pitch.toFixed(1)}°, yaw ${yaw.toFixed(1)}°`];
  // each part read only where the message has it (the guard checks a part's type, not that
  // the parts come together)
  if ("sigma_inclination_deg" in fused) {
    const heading = fused.sigma_heading_deg == null ? "free" : `${fused.sigma_heading_deg.toFixed(2)}°`;
    parts.push(`1σ inclination ${fused.sigma_inclination_deg.toFixed(2)}°, heading ${heading}`);
  }
  const flags = "flags" in fused ? fused.flags : undefined;
  if (flags) parts.push(...FLAG_WORDS.filter(([key]) => flags[key]).map(([, words]) => words));
  return parts.join(" · ");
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
  const orientation = fused && "wxyz" in fused ? fused : undefined;
  const sigma = orientation?.sigma_deg != null ? ` (${orientation.filter} 1σ ${orientation.sigma_deg.toFixed(2)}°)` : "";
  $("fused-readout").textContent = !fused
    ? ""
    : orientation?.error_deg !== undefined
      ? `· fused orientation ${orientation.error_deg.toFixed(2)}° from the rig's${sigma}`
      : `· ${fused.note ?? "fused orientation shown"}${sigma}`;
  $("fused-detail").textContent = fused ? fusedDetail(fused) : "";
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

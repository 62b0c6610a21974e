// Results page, "Temperature": each bias against the die's temperature — the poses' apparent
// bias per temperature bin beside the fitted polynomial — and the thermal coefficients.
import type { Calibration, SensorCal } from "../api";
import { $ } from "../dom";
import { LineChart, type LineSeries } from "../plots";

type Thermal = NonNullable<SensorCal["thermal"]>;
const AXES = ["x", "y", "z"];
const COLORS = ["#d9480f", "#2f9e44", "#1971c2"];
const SENSORS = [
  { key: "accelerometer", scale: 1000, unit: "mg", perC: "mg/°C" },
  { key: "gyroscope", scale: 1, unit: "°/s", perC: "°/s/°C" },
] as const;
let charts: Record<(typeof SENSORS)[number]["key"], LineChart>;

/** The contract's bias(T) − bias: Σ c[k−1] (T − T₀)^k, T held within the fitted span. */
export function thermalOffset(thermal: Thermal, temp: number): number[] {
  const t = Math.min(Math.max(temp, thermal.t_min_c ?? -Infinity), thermal.t_max_c ?? Infinity);
  const d = t - thermal.t_ref_c;
  return [0, 1, 2].map((axis) => thermal.coeffs.reduce((sum, c, k) => sum + c[axis] * d ** (k + 1), 0));
}

/** A section's bias at `temp` (°C): its bias where it has no temperature model. */
export function biasAt(section: SensorCal, temp: number): number[] {
  const offset = section.thermal ? thermalOffset(section.thermal, temp) : [0, 0, 0];
  return section.bias.map((b, i) => b + offset[i]);
}

function coefficients(thermal: Thermal, scale: number, perC: string): string {
  return thermal.coeffs
    .map((c, k) => {
      const std = thermal.coeffs_std?.[k];
      const unit = k === 0 ? perC : `${perC.replace("/°C", "")}/°C${k + 1 === 2 ? "²" : "³"}`;
      return `c${k + 1} = ` + c.map((v, i) => `${(v * scale).toPrecision(3)}${std ? ` ± ${(std[i] * scale).toPrecision(2)}` : ""}`).join(", ") + ` ${unit}`;
    })
    .join("; ");
}

export function showThermal(cal: Calibration): void {
  const report = cal.report?.thermal;
  const panel = $("panel-thermal");
  panel.hidden = !report;
  if (!report) return;
  const [lo, hi] = report.span_c;
  if (!report.modelled) {
    $("thermal-summary").textContent = `The die held ${report.t_ref_c.toFixed(1)} °C (the poses span ${(hi - lo).toFixed(2)} °C): the biases are constants at that temperature. Sweep while the IMU warms (the warmup plan) to calibrate their temperature dependence.`;
    for (const s of SENSORS) $(`plot-thermal-${s.key}`).hidden = true;
    return;
  }
  const lines: string[] = [];
  for (const s of SENSORS) {
    const points = report[s.key];
    const section = cal[s.key];
    const container = $(`plot-thermal-${s.key}`);
    container.hidden = !points || !section.thermal;
    if (!points || !section.thermal) continue;
    const thermal = section.thermal;
    lines.push(`${s.key}: order ${thermal.order ?? thermal.coeffs.length}, ${coefficients(thermal, s.scale, s.perC)}`);
    // the fitted curve on a fine grid, the binned poses at their own temperatures
    const grid = Array.from({ length: 41 }, (_, i) => lo + ((hi - lo) * i) / 40);
    const x = [...new Set([...grid, ...points.temp_c])].sort((a, b) => a - b);
    const at = new Map(points.temp_c.map((t, i) => [t, points.bias[i]]));
    const series: LineSeries[] = [];
    AXES.forEach((axis, i) => {
      series.push({
        label: `${axis} poses`,
        values: x.map((t) => {
          const b = at.get(t);
          return b === undefined ? null : (b[i] - section.bias[i]) * s.scale;
        }),
        color: COLORS[i],
        line: false,
      });
      series.push({ label: `${axis} fitted`, values: x.map((t) => thermalOffset(thermal, t)[i] * s.scale), color: COLORS[i], dash: [5, 3], points: false });
    });
    charts[s.key].show(x, series);
  }
  const determined = report.determined ? "" : " The span is too small to determine this order: the coefficients lean on their priors.";
  $("thermal-summary").textContent = `The poses span ${lo.toFixed(1)}–${hi.toFixed(1)} °C; biases as polynomials about ${report.t_ref_c.toFixed(1)} °C (held at the span's ends outside it).${determined} ${lines.join(" · ")}`;
}

export function initThermalPanel(): void {
  charts = {
    accelerometer: new LineChart($("plot-thermal-accelerometer"), "Accelerometer bias against the die's temperature (change from its value at the reference)", "temperature (°C)", "mg"),
    gyroscope: new LineChart($("plot-thermal-gyroscope"), "Gyroscope bias against the die's temperature", "temperature (°C)", "°/s"),
  };
}

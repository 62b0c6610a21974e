// History page: each device's calibrations over time and the drift of its main parameters.
import { api, type History } from "../api";
import { $, fillSelect, fillTable, Latest, tableHead, timeOf } from "../dom";
import { LineChart } from "../plots";

let history: History | null = null;
const HALF_HOUR = 1800;
let charts: Record<"accBias" | "accScale" | "gyroBias" | "magBias", LineChart>;

const GROUPS = [
  ["accBias", "acc_bias", "Accelerometer bias", "g"],
  ["accScale", "acc_scale", "Accelerometer scale (matrix diagonal)", ""],
  ["gyroBias", "gyro_bias", "Gyroscope bias", "deg/s"],
  ["magBias", "mag_bias", "Magnetometer bias", "µT"],
] as const;

function show(): void {
  const key = $<HTMLSelectElement>("history-device").value;
  const group = history?.devices.find((d) => `${d.device}|${d.method}` === key);
  if (!group) {
    $("history-summary").textContent = "No calibrations stored yet: fit a run on the Results page.";
    return;
  }
  const cals = group.calibrations;
  const rigs = group.rigs.length ? ` on ${group.rigs.length > 1 ? "rigs" : "rig"} ${group.rigs.join(", ")}` : "";
  const drift = Object.entries(group.drift).filter(([, d]) => d.sigmas !== null);
  const undetermined = Object.entries(group.drift).filter(([, d]) => d.determined === false).map(([name]) => name.replaceAll("_", " "));
  const worst = drift.sort((a, b) => (b[1].sigmas ?? 0) - (a[1].sigmas ?? 0))[0];
  $("history-summary").textContent =
    cals.length < 2
      ? `One calibration of ${group.device} (${group.method})${rigs}; drift shows from the second on.`
      : `${cals.length} calibrations of ${group.device} (${group.method})${rigs} from ${timeOf(cals[0].created)} to ${timeOf(cals[cals.length - 1].created)}.` +
        (worst ? ` Largest change since the first: ${worst[0].replaceAll("_", " ")}, ${(worst[1].sigmas ?? 0).toFixed(1)}σ${(worst[1].sigmas ?? 0) > 3 ? " — more than the fits' uncertainty explains: recalibrate, or check the part" : " — within the fits' uncertainty"}.` : "") +
        (undetermined.length ? ` Not compared (one of the two sweeps did not determine them): ${undetermined.join(", ")}.` : "") +
        (group.compared_at_c != null ? ` Biases compared at ${group.compared_at_c.toFixed(1)} °C (the first calibration's), through each calibration's temperature model where it has one.` : "") +
        (group.notes.length ? ` ${group.notes.join("; ")}.` : "");
  const table = $<HTMLTableElement>("history-table");
  tableHead(table, ["calibration", "run", "rig", "created", "fitted at", "acc bias x (mg)", "gyro bias x (°/s)", "mag bias x (µT)"]);
  fillTable(
    table,
    cals.map((c) => ({
      key: c.id,
      cells: [c.id, c.run_id, c.rig ?? "—", timeOf(c.created), c.temp_c != null ? `${c.temp_c.toFixed(1)} °C${c.thermal ? " (model)" : ""}` : "—", (1000 * c.parameters.acc_bias_x.value).toFixed(2), c.parameters.gyro_bias_x.value.toFixed(3), c.parameters.mag_bias_x.value.toFixed(2)],
    })),
  );
  const x = cals.map((c) => c.created);
  // The time axis spans the calibrations with a margin (a single one: the hour around it),
  // not uPlot's years, nor hours that would crowd the points into the middle.
  const [first, last] = [Math.min(...x), Math.max(...x)];
  const pad = last > first ? 0.08 * (last - first) : HALF_HOUR;
  for (const [chartKey, prefix] of GROUPS) {
    charts[chartKey].show(
      x,
      ["x", "y", "z"].map((axis) => ({ label: axis, values: cals.map((c) => c.parameters[`${prefix}_${axis}`].value), points: true })),
      [first - pad, last + pad],
    );
  }
}

/** The device and method to open on: the latest full calibration's (else the latest). */
function latestFull(h: History): string | undefined {
  const newest = (d: History["devices"][number]) => Math.max(...d.calibrations.map((c) => c.created));
  const ranked = [...h.devices].sort((a, b) => Number(b.method === "full") - Number(a.method === "full") || newest(b) - newest(a));
  return ranked[0] ? `${ranked[0].device}|${ranked[0].method}` : undefined;
}

const requests = new Latest();

export async function enterHistoryPage(): Promise<void> {
  const newest = requests.begin();
  const answer = await api.history();
  if (!newest()) return; // the page was entered again meanwhile
  history = answer;
  const select = $<HTMLSelectElement>("history-device");
  const options: [string, string][] = history.devices.map((d) => [`${d.device}|${d.method}`, `${d.device} · ${d.method} (${d.calibrations.length})`]);
  fillSelect(select, options, select.value || latestFull(history));
  show();
}

export function initHistoryPage(): void {
  charts = Object.fromEntries(
    GROUPS.map(([key, prefix, title, unit]) => [key, new LineChart($(`plot-history-${prefix.replace("_", "-")}`), title, "calibrated on", unit, { timeX: true, height: 180 })]),
  ) as typeof charts;
  $("history-device").addEventListener("change", show);
}

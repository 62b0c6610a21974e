// Rig page, "Rig health": the rig's own calibration (issue 17), its history and its drift.
import { api, type RigGeometry, type RigHealth } from "../api";
import { $, errorText, fillTable, Latest, setStatus } from "../dom";
import { shared } from "../state";

interface Parameter {
  name: string;
  unit: string;
  digits: number;
  /** The raw number in a geometry (or in its σ); undefined where the geometry lacks it. */
  raw: (g: RigGeometry) => number | undefined;
  /** shown = (raw − offset) · scale; σ shown = σ · scale */
  offset?: number;
  scale?: number;
}

const PARAMETERS: Parameter[] = [
  { name: "servo 2 off square (about x)", unit: "°", digits: 3, raw: (g) => g.servo2_axis_deg?.[0] },
  { name: "base tilt about x", unit: "°", digits: 3, raw: (g) => g.base_tilt_deg?.[0] },
  { name: "base tilt about y", unit: "°", digits: 3, raw: (g) => g.base_tilt_deg?.[1] },
  { name: "q1 pot gain − 1", unit: " %", digits: 2, raw: (g) => g.pot_gain?.[0], offset: 1, scale: 100 },
  { name: "q2 pot gain − 1", unit: " %", digits: 2, raw: (g) => g.pot_gain?.[1], offset: 1, scale: 100 },
  { name: "servo 2's field, x", unit: " µT", digits: 2, raw: (g) => g.servo2_field_uT?.[0] },
  { name: "servo 2's field, along its axis", unit: " µT", digits: 2, raw: (g) => g.servo2_field_uT?.[2] },
  { name: "holding current's field", unit: " µT", digits: 2, raw: (g) => norm(g.holding_field_uT) },
];

function norm(v: number[] | undefined): number | undefined {
  return v === undefined ? undefined : Math.hypot(...v);
}

function valueOf(p: Parameter, g: RigGeometry | undefined): number | undefined {
  const raw = g ? p.raw(g) : undefined;
  return raw === undefined ? undefined : (raw - (p.offset ?? 0)) * (p.scale ?? 1);
}

function sigmaOf(p: Parameter, std: RigGeometry): number | undefined {
  const raw = p.raw(std);
  return raw === undefined ? undefined : raw * (p.scale ?? 1);
}

function shown(value: number | undefined, p: Parameter): string {
  return value === undefined ? "—" : `${value.toFixed(p.digits)}${p.unit}`;
}

function show(health: RigHealth): void {
  $("rig-health-name").textContent = health.rig;
  const latest = health.latest?.calibration;
  const before = health.history.length > 1 ? health.history[health.history.length - 2].calibration : undefined;
  setStatus(
    "rig-health-status",
    latest
      ? `calibrated by the full fit of sweep ${health.latest?.run_id} on ${new Date((health.latest?.created ?? 0) * 1000).toLocaleString()}`
      : "Not calibrated yet: the full fit of a sweep on this rig calibrates it (two mounts and a torque check see most of it).",
    latest ? "ok" : "",
  );
  const drift = $("rig-health-drift");
  drift.hidden = health.drift.length === 0;
  drift.textContent = health.drift.length ? `Changed since the rig's previous calibration: ${health.drift.join("; ")}` : "";
  $("rig-health-words").replaceChildren(
    ...(latest?.words ?? []).map((w) => {
      const li = document.createElement("li");
      li.textContent = w;
      return li;
    }),
  );
  fillTable(
    $<HTMLTableElement>("rig-health-params"),
    latest
      ? PARAMETERS.map((p) => {
          const now = valueOf(p, latest.geometry);
          const sigma = sigmaOf(p, latest.std);
          const was = valueOf(p, before?.geometry);
          const held = sigma === 0 || sigma === undefined;
          const change = now !== undefined && was !== undefined ? now - was : undefined;
          return {
            key: p.name,
            cells: [
              p.name,
              shown(now, p),
              held ? "held" : shown(sigma, p),
              shown(was, p),
              change === undefined ? "—" : `${change >= 0 ? "+" : ""}${change.toFixed(p.digits)}${p.unit}`,
            ],
          };
        })
      : [],
  );
  fillTable(
    $<HTMLTableElement>("rig-health-history"),
    [...health.history].reverse().map((entry) => {
      const g = entry.calibration.geometry;
      return {
        key: entry.id,
        cells: [
          new Date(entry.created * 1000).toLocaleString(),
          entry.run_id,
          shown(valueOf(PARAMETERS[0], g), PARAMETERS[0]),
          `${Math.hypot(...(g.base_tilt_deg ?? [0, 0])).toFixed(3)}°`,
          `${Math.hypot(...(g.servo2_field_uT ?? [0, 0, 0])).toFixed(2)} µT`,
        ],
      };
    }),
  );
}

const requests = new Latest();

export async function refreshRigHealth(): Promise<void> {
  const panel = $("panel-rig-health");
  panel.hidden = shared.connected === null;
  if (panel.hidden) return;
  const newest = requests.begin(); // a run's end and a rig event can ask at once
  try {
    const health = await api.rigCalibration();
    if (newest()) show(health);
  } catch (err) {
    if (newest()) setStatus("rig-health-status", errorText(err), "error");
  }
}

export function initRigHealth(): void {
  shared.on("rig", () => void refreshRigHealth());
  shared.on("runs", () => void refreshRigHealth());
  // A fit on the Results page calibrates the rig too: look again when the operator comes back.
  window.addEventListener("hashchange", () => {
    if (location.hash === "#rig" || location.hash === "") void refreshRigHealth();
  });
}

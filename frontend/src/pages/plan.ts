// Plan page: edit the pose grid, check what it determines, preview it in 3D, use it.
import { api, type Optimization, type OptimizedPlan, type PlanCheck, type PlanPreview, type SweepPlan } from "../api";
import { $, errorText, fillSelect, setStatus, tableHead } from "../dom";
import { ScatterChart } from "../plots";
import { shared } from "../state";

let grid: ScatterChart;
let checked: SweepPlan | null = null;

const num = (id: string): number => Number($<HTMLInputElement>(id).value);
const setNum = (id: string, v: number): void => void ($<HTMLInputElement>(id).value = String(v));

const GRID_FIELDS = ["q1-start", "q1-stop", "q1-step", "q2-start", "q2-stop", "q2-step"];

/** The editor shows `plan`: a grid in its fields; an explicit list of poses (an optimized
 *  plan) leaves the grid's fields empty and locked, so they never show another plan's grid. */
function load(plan: SweepPlan): void {
  const explicit = Array.isArray(plan.poses);
  for (const id of GRID_FIELDS) {
    $<HTMLInputElement>(id).disabled = explicit;
    if (explicit) $<HTMLInputElement>(id).value = "";
  }
  $("grid-legend").textContent = explicit
    ? `Poses: ${plan.poses?.length ?? 0} chosen by imulab (no grid; pick a preset to edit a grid)`
    : "Pose grid (degrees, DH convention)";
  for (const axis of ["q1", "q2"] as const) {
    if (!plan[axis] || explicit) continue;
    setNum(`${axis}-start`, plan[axis]?.start_deg ?? 0);
    setNum(`${axis}-stop`, plan[axis]?.stop_deg ?? 0);
    setNum(`${axis}-step`, plan[axis]?.step_deg ?? 1);
  }
  setNum("plan-samples", plan.samples_per_pose);
  setNum("plan-settle", plan.settle_s);
  setNum("plan-speed", plan.speed_rpm);
  setNum("plan-mounts", plan.mounts);
  setNum("plan-cycles", plan.cycles ?? 1);
  $<HTMLInputElement>("plan-serpentine").checked = plan.serpentine;
  $<HTMLInputElement>("plan-torque-check").checked = plan.torque_check;
}

function edited(): SweepPlan {
  const axis = (name: string) => ({ start_deg: num(`${name}-start`), stop_deg: num(`${name}-stop`), step_deg: num(`${name}-step`) });
  return {
    name: "custom",
    q1: axis("q1"),
    q2: axis("q2"),
    samples_per_pose: num("plan-samples"),
    settle_s: num("plan-settle"),
    speed_rpm: num("plan-speed"),
    serpentine: $<HTMLInputElement>("plan-serpentine").checked,
    mounts: num("plan-mounts"),
    cycles: num("plan-cycles"),
    torque_check: $<HTMLInputElement>("plan-torque-check").checked,
  };
}

function minutes(s: number): string {
  return s < 120 ? `${s.toFixed(0)} s` : `${(s / 60).toFixed(1)} min`;
}

function show(preview: PlanPreview, seedGrid?: PlanCheck): void {
  const { check } = preview;
  $("panel-plan-result").hidden = false;
  const mounts = preview.plan.mounts;
  const error = check.orientation_error_deg;
  $("plan-summary").textContent =
    `${check.poses} poses${mounts > 1 ? ` over ${mounts} mounts` : ""}, ${check.duration_words}` +
    (error != null ? `; predicted held-out orientation error ${error.toFixed(4)}°` : "") +
    (seedGrid?.orientation_error_deg != null && error != null
      ? ` — the seed grid: ${seedGrid.poses} poses, ${minutes(seedGrid.duration_s)}, ${seedGrid.orientation_error_deg.toFixed(4)}° (this plan ${(error / seedGrid.orientation_error_deg).toFixed(2)}× its error in ${((100 * check.duration_s) / seedGrid.duration_s).toFixed(0)} % of its time).`
      : ".");
  const imuNotes = check.notes.filter((n) => !n.startsWith("the rig"));
  const notes = imuNotes.length ? check.notes : ["Every parameter of the IMU's calibration is determined by this plan.", ...check.notes];
  $("plan-notes").replaceChildren(
    ...notes.map((n) => {
      const li = document.createElement("li");
      li.textContent = n;
      return li;
    }),
  );
  const mountsSeen = [...new Set(preview.poses.map((p) => p[0]))].sort((a, b) => a - b);
  grid.show(
    mountsSeen.map((m) => {
      const mine = preview.poses.filter((p) => p[0] === m);
      return { label: `poses (mount ${m})`, x: mine.map((p) => p[1]), y: mine.map((p) => p[2]) };
    }),
  );
  // the server's rows, as `imulab plan check` prints them: σ in its unit, determined or not
  const table = $<HTMLTableElement>("plan-std");
  tableHead(table, ["parameter", "predicted σ", "unit", "determined", ...(seedGrid ? ["seed grid σ"] : [])]);
  const seedStd = new Map((seedGrid?.rows ?? []).map((r) => [r.name, r.std]));
  const body = table.tBodies[0] ?? table.createTBody();
  body.replaceChildren(
    ...check.rows.map((row) => {
      const tr = document.createElement("tr");
      // the rig's own parameters (its geometry and magnets) are estimated with the IMU's
      tr.className = [row.determined ? "" : "warn", row.name.startsWith("rig ") ? "rig" : ""].join(" ").trim();
      const grid = seedStd.get(row.name);
      for (const text of [row.name, row.std.toPrecision(2), row.unit, row.determined ? "yes" : "no — prior only", ...(seedGrid ? [grid !== undefined ? grid.toPrecision(2) : "—"] : [])]) {
        const td = document.createElement("td");
        td.textContent = text;
        tr.append(td);
      }
      return tr;
    }),
  );
}

const OPTIMIZE_POLL_MS = 500;

/** The optimization job until it ends, its progress shown as it goes. */
async function awaitOptimization(job: Optimization): Promise<OptimizedPlan> {
  while (job.status === "queued" || job.status === "running") {
    const phase = job.status === "queued" ? "waiting for another optimization" : job.phase;
    setStatus("plan-status", `optimizing… ${job.progress.done}% (${phase})`);
    await new Promise((resolve) => setTimeout(resolve, OPTIMIZE_POLL_MS));
    job = await api.optimization(job.id);
  }
  if (job.status !== "completed" || !job.result) throw new Error(job.error ?? `the optimization was ${job.status}`);
  return job.result;
}

async function optimizePlan(request: { budget_s?: number; target_deg?: number }): Promise<void> {
  setStatus("plan-status", "optimizing…");
  try {
    const result = await awaitOptimization(await api.optimize({ ...request, mounts: num("plan-mounts") || 2 }));
    checked = result.plan;
    load(result.plan);
    const preset = $<HTMLSelectElement>("plan-preset");
    if (![...preset.options].some((o) => o.value === "optimized")) preset.add(new Option("optimized (imulab's poses)", "optimized"));
    preset.value = "optimized";
    show(result, result.seed_grid);
    setStatus("plan-status", `optimized: ${result.plan.poses?.length ?? 0} poses chosen by imulab; shown in the 3D view`, "ok");
    $<HTMLButtonElement>("plan-use").disabled = false;
  } catch (err) {
    checked = null;
    $<HTMLButtonElement>("plan-use").disabled = true;
    setStatus("plan-status", errorText(err), "error");
  }
}

async function checkPlan(): Promise<void> {
  // an optimized plan is its poses: checked as it is (its grid fields are empty)
  const optimized = $<HTMLSelectElement>("plan-preset").value === "optimized" && checked?.poses;
  const plan = optimized && checked ? checked : edited();
  setStatus("plan-status", "checking…");
  try {
    const preview = await api.preview(plan);
    checked = preview.plan;
    show(preview);
    setStatus("plan-status", "checked; the small axes in the 3D view are the IMU at each pose", "ok");
    $<HTMLButtonElement>("plan-use").disabled = false;
  } catch (err) {
    checked = null;
    $<HTMLButtonElement>("plan-use").disabled = true;
    setStatus("plan-status", errorText(err), "error");
  }
}

export function initPlanPage(): void {
  grid = new ScatterChart($("plan-grid-plot"), "Pose grid", "q1 (°)", "q2 (°)", false);
  const presets = Object.keys(shared.plans);
  fillSelect($<HTMLSelectElement>("plan-preset"), presets.map((p) => [p, p]), "seed");
  const fromPreset = () => {
    const name = $<HTMLSelectElement>("plan-preset").value;
    if (name === "optimized") {
      if (checked) load(checked);
      return;
    }
    const { poses: _count, ...preset } = shared.plans[name];
    load(preset);
  };
  $("plan-preset").addEventListener("change", fromPreset);
  fromPreset();
  $("panel-plan").addEventListener("input", () => void ($<HTMLButtonElement>("plan-use").disabled = true));
  $("plan-check").addEventListener("click", () => void checkPlan());
  $("opt-budget").addEventListener("click", () => void optimizePlan({ budget_s: 60 * num("opt-minutes") }));
  $("opt-target-go").addEventListener("click", () => void optimizePlan({ target_deg: num("opt-target") }));
  $("plan-use").addEventListener("click", () => {
    if (!checked) return;
    shared.customPlan = checked;
    shared.emit("plans");
    location.hash = "#sweep";
  });
}

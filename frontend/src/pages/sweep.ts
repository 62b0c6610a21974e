// Sweep page: start a plan, steer it, answer remount prompts, watch the pose grid fill.
import { api, type Job, type SweepPlan } from "../api";
import { $, errorText, fillSelect, fillTable, setStatus, tableHead } from "../dom";
import { LineChart, type LineSeries } from "../plots";
import { shared } from "../state";

let gridFor: string | null = null;
let cells = new Map<number, HTMLElement>();

function planOptions(): void {
  const select = $<HTMLSelectElement>("plan");
  const previous = select.value || "quick";
  const options: [string, string][] = Object.entries(shared.plans).map(([name, p]) => [name, `${name} (${p.poses} poses per mount)`]);
  if (shared.customPlan) {
    const c = shared.customPlan;
    const what = c.poses
      ? `${c.poses.length} chosen poses`
      : `q1 ${c.q1?.start_deg}–${c.q1?.stop_deg}° step ${c.q1?.step_deg}, q2 ${c.q2?.start_deg}–${c.q2?.stop_deg}° step ${c.q2?.step_deg}`;
    options.unshift(["custom", `${c.name === "custom" ? "custom from the editor" : c.name} (${what})`]);
  }
  options.push(["adaptive", "adaptive (refit and re-plan as poses arrive)"]);
  fillSelect(select, options, shared.customPlan ? "custom" : previous);
  if (shared.customPlan) $<HTMLInputElement>("mounts").value = String(shared.customPlan.mounts);
  // an explicit plan's mounts are its poses' (the field is set, and locked, by describePlan)
  describePlan();
}

function describePlan(): void {
  const name = $<HTMLSelectElement>("plan").value;
  $("adaptive-row").hidden = name !== "adaptive";
  if (name === "adaptive") {
    $("hold-row").hidden = true;
    $<HTMLInputElement>("mounts").disabled = false;
    $("plan-info").textContent = "imulab plans the first poses, refits as they arrive, re-plans the rest on what it learnt, and stops at the target or when the rig time is spent";
    return;
  }
  const p = name === "custom" ? shared.customPlan : shared.plans[name];
  const hold = p?.hold_s != null;
  $("hold-row").hidden = !hold;
  $<HTMLInputElement>("mounts").disabled = hold || Array.isArray(p?.poses); // an explicit plan's mounts are its poses'
  if (hold && p) {
    $<HTMLInputElement>("hold-min").value = String(Math.round((p.hold_s ?? 0) / 60));
    $<HTMLInputElement>("mounts").value = "1";
    $("plan-info").textContent =
      `a static hold at q1 = ${p.q1?.start_deg}°, q2 = ${p.q2?.start_deg}°, stored every ${p.samples_per_pose} samples: ` +
      "the IMU's noise (analyse it on the Results page); a random walk shows once a ninth of the hold reaches twice the τ where it overtakes the white noise: hours for a good part, and the Noise panel says how long";
    return;
  }
  $("plan-info").textContent = p ? `${p.samples_per_pose} samples per pose, settle ${p.settle_s} s, ${p.speed_rpm} rpm` : "";
}

/** The plan to start: a preset by name, the editor's, or a hold for the minutes asked. */
function chosenPlan(): string | SweepPlan {
  const name = $<HTMLSelectElement>("plan").value;
  if (name === "custom" && shared.customPlan) return shared.customPlan;
  const preset = shared.plans[name];
  if (preset?.hold_s == null) return name;
  const { poses: _poses, ...plan } = preset;
  return { ...plan, hold_s: 60 * Number($<HTMLInputElement>("hold-min").value) };
}

function updateButtons(): void {
  const job = shared.job;
  const active = shared.sweepActive;
  $<HTMLButtonElement>("start").disabled = !shared.connected || active;
  $<HTMLButtonElement>("pause").disabled = job?.state !== "running";
  $<HTMLButtonElement>("resume").disabled = job?.state !== "paused" && job?.state !== "fault";
  $<HTMLButtonElement>("abort").disabled = !active;
}

async function buildGrid(job: Job): Promise<void> {
  gridFor = job.id;
  const poses = await api.sweepPoses(job.id);
  const container = $("pose-grid");
  container.replaceChildren();
  cells = new Map();
  const mounts = [...new Set(poses.map((p) => p[1]))];
  for (const mount of mounts) {
    const mine = poses.filter((p) => p[1] === mount);
    const q1s = [...new Set(mine.map((p) => p[2]))].sort((a, b) => a - b);
    const q2s = [...new Set(mine.map((p) => p[3]))].sort((a, b) => a - b);
    // a warm-up visits the grid several times: one band of rows per visit
    const visits = new Map<string, number>();
    const cycleOf = mine.map((p) => {
      const key = `${p[2]},${p[3]}`;
      const n = visits.get(key) ?? 0;
      visits.set(key, n + 1);
      return n;
    });
    const block = document.createElement("div");
    block.className = "pose-block";
    const title = document.createElement("p");
    title.className = "hint";
    title.textContent = `mount ${mount} (${shared.config.mounts[mount]?.name ?? "?"}): q1 down ${q1s[0]}…${q1s[q1s.length - 1]}°, q2 across ${q2s[0]}…${q2s[q2s.length - 1]}°`;
    const grid = document.createElement("div");
    grid.className = "pose-cells";
    grid.style.gridTemplateColumns = `repeat(${q2s.length}, minmax(5px, 22px))`;
    mine.forEach(([index, , q1, q2], k) => {
      const cell = document.createElement("span");
      cell.className = "cell pending";
      cell.title = `pose ${index}: q1 = ${q1}°, q2 = ${q2}°` + (cycleOf[k] ? ` (cycle ${cycleOf[k] + 1})` : "");
      cell.style.gridRow = String(cycleOf[k] * q1s.length + q1s.indexOf(q1) + 1);
      cell.style.gridColumn = String(q2s.indexOf(q2) + 1);
      cell.dataset.pose = String(index);
      grid.append(cell);
      cells.set(index, cell);
    });
    block.append(title, grid);
    container.append(block);
  }
  paintGrid(job);
}

function paintGrid(job: Job): void {
  const failed = new Set(job.failed_poses);
  for (const [index, cell] of cells) {
    let state = index < job.poses_done ? "done" : "pending";
    if (index === job.pose && job.phase && !job.exit_status) state = job.phase === "measuring" ? "measuring" : "settling";
    if (failed.has(index)) state = "failed";
    cell.className = `cell ${state}`;
  }
}

let adaptiveChart: LineChart | null = null;
let adaptiveSteps = -1;

/** An adaptive sweep's refits: the predicted error against rig time, the σ, why it stopped. */
function showAdaptive(job: Job): void {
  const a = job.adaptive;
  $("panel-adaptive").hidden = !a;
  if (!a || a.steps.length === adaptiveSteps) return;
  adaptiveSteps = a.steps.length;
  const last = a.steps[a.steps.length - 1];
  const target = a.target_deg != null ? `target ${a.target_deg}°, ` : "";
  $("adaptive-summary").textContent = last
    ? `after ${last.poses_done} poses (${last.spent_s.toFixed(0)} of ${a.budget_s.toFixed(0)} s): predicted ${last.predicted_deg.toFixed(4)}° (${target}refit ${(1000 * last.refit_s).toFixed(0)} ms) — ${a.stopped ? `stopped: ${a.stopped}` : last.reason}`
    : "the first poses: no refit yet";
  if (!a.steps.length) return;
  adaptiveChart ??= new LineChart($("plot-adaptive"), "Predicted held-out orientation error as the poses arrive", "rig time (s)", "deg", { logY: true });
  const x = a.steps.map((s) => s.spent_s);
  const series: LineSeries[] = [{ label: "predicted error (°)", values: a.steps.map((s) => s.predicted_deg) }];
  if (a.target_deg != null) series.push({ label: "target", values: x.map(() => a.target_deg ?? null), dash: [4, 4], points: false, color: "#868e96" });
  adaptiveChart.show(x, series);
  const names = Object.keys(last?.std ?? {});
  const table = $<HTMLTableElement>("adaptive-table");
  tableHead(table, ["poses", "rig time", "predicted", ...names.map((n) => `σ ${n}`), "then"]);
  fillTable(
    table,
    a.steps.map((s) => ({
      key: String(s.poses_done),
      cells: [String(s.poses_done), `${s.spent_s.toFixed(0)} s`, `${s.predicted_deg.toFixed(4)}°`, ...names.map((n) => (s.std[n] ?? 0).toPrecision(2)), s.reason],
    })),
  );
}

const PHASES: Record<string, string> = {
  moving: "moving to the pose",
  settling: "waiting to settle",
  measuring: "recording samples",
};

/** A static hold's progress in minutes held and left (rig time), or null for a sweep. */
function holdProgress(job: Job): string | null {
  const plan = job.plan as { hold_s?: number | null; samples_per_pose?: number } | undefined;
  if (!plan?.hold_s || !plan.samples_per_pose) return null;
  const rate = Number(shared.connected?.sample_rate_hz) || 67.76;
  const held = Math.min(plan.hold_s, (job.poses_done * plan.samples_per_pose) / rate) / 60;
  const total = plan.hold_s / 60;
  const speed = Number(shared.connected?.clock_speed) || 1;
  return `${held.toFixed(1)} of ${total.toFixed(0)} min held, about ${((total - held) / speed).toFixed(1)} min left`;
}

export function showJob(job: Job): void {
  shared.job = job;
  // a page opened (or reloaded) during a sweep shows that sweep's mounts, not the default
  const planMounts = (job.plan as { mounts?: number } | undefined)?.mounts;
  if (shared.sweepActive && planMounts) $<HTMLInputElement>("mounts").value = String(planMounts);
  const bar = $<HTMLProgressElement>("progress");
  bar.max = Math.max(1, job.poses_total);
  bar.value = job.poses_done;
  let text = `${job.state.replaceAll("_", " ")} · pose ${job.poses_done} / ${job.poses_total}`;
  const held = holdProgress(job);
  if (held) text = `${job.state.replaceAll("_", " ")} · ${held}`;
  if (job.temp_c != null && job.temp_span_c) {
    const [lo, hi] = job.temp_span_c;
    text += ` · IMU ${job.temp_c.toFixed(1)} °C, span so far ${(hi - lo).toFixed(1)} °C (${lo.toFixed(1)}–${hi.toFixed(1)})`;
  }
  if (job.state === "fault" && job.fault) text = `paused by a fault: ${job.fault} (fix it, then Resume)`;
  if (job.exit_status) text = `${job.exit_status}: ${job.reason} (${held ?? `${job.poses_done} / ${job.poses_total} poses`})`;
  const kind = job.exit_status === "failed" || job.state === "fault" ? "error" : job.exit_status ? "ok" : "";
  setStatus("sweep-status", text, kind);
  $("sweep-phase").textContent = job.pose !== null && job.phase && !job.exit_status ? `pose ${job.pose}: ${PHASES[job.phase] ?? job.phase}` : "";
  $("remount").hidden = job.remount === null;
  if (job.remount) $("remount-text").textContent = job.remount.instruction;
  const pill = $("job-pill");
  pill.hidden = !shared.sweepActive;
  pill.textContent = `sweep ${job.state.replaceAll("_", " ")} ${job.poses_done}/${job.poses_total}`;
  showAdaptive(job);
  const planned = job.adaptive?.planned.length ?? 0;
  if (gridFor !== job.id || (job.adaptive && cells.size !== planned)) void buildGrid(job);
  else paintGrid(job);
  updateButtons();
  shared.emit("job");
}

let polling = false;
let pollAgain = false;

/** The running sweep's state, polled every second and on its documents; one poll at a time, so
 *  that on a slow server the answers cannot pile up or arrive out of order (a call meanwhile
 *  polls once more after it). */
export async function refreshJob(): Promise<void> {
  if (!shared.job || !shared.sweepActive) return; // an ended sweep does not change
  if (polling) {
    pollAgain = true;
    return;
  }
  polling = true;
  try {
    const before = shared.job;
    const job = await api.sweep(before.id);
    showJob(job);
    if (job.exit_status !== null && before.exit_status === null) shared.emit("runs");
  } catch (err) {
    setStatus("sweep-status", errorText(err), "error");
  } finally {
    polling = false;
    if (pollAgain) {
      pollAgain = false;
      void refreshJob();
    }
  }
}

async function startSweep(): Promise<void> {
  try {
    const mounts = Number($<HTMLInputElement>("mounts").value);
    if ($<HTMLSelectElement>("plan").value === "adaptive") {
      const target = Number($<HTMLInputElement>("adaptive-target").value);
      setStatus("sweep-status", "planning the first poses…");
      showJob(await api.startAdaptive({ budget_s: 60 * Number($<HTMLInputElement>("adaptive-budget").value), target_deg: target > 0 ? target : null }, mounts));
      return;
    }
    showJob(await api.startSweep(chosenPlan(), mounts));
  } catch (err) {
    setStatus("sweep-status", errorText(err), "error");
  }
}

async function steer(action: (id: string) => Promise<Job>): Promise<void> {
  if (!shared.job) return;
  try {
    showJob(await action(shared.job.id));
  } catch (err) {
    setStatus("sweep-status", errorText(err), "error");
  }
}

export function initSweepPage(): void {
  planOptions();
  $("plan").addEventListener("change", describePlan);
  shared.on("plans", planOptions);
  shared.on("rig", updateButtons);
  $("start").addEventListener("click", () => void startSweep());
  $("pause").addEventListener("click", () => void steer(api.pause));
  $("resume").addEventListener("click", () => void steer(api.resume));
  $("abort").addEventListener("click", () => void steer(api.abort));
  $("remounted").addEventListener("click", () => void steer(api.remounted));
  updateButtons();
}

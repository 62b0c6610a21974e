// Training page: train a route on a run, live loss curves, predicted vs true angles, download.
import { api, type Training, type TrainRequest } from "../api";
import { $, errorText, fillSelect, fillTable, Latest, setLink, setStatus, tableHead } from "../dom";
import { LineChart, ScatterChart } from "../plots";
import { shared } from "../state";

let current: Training | null = null;
let loss: LineChart;
let predQ1: ScatterChart;
let predQ2: ScatterChart;
const ACTIVE = ["queued", "running"];
const calibrationRequests = new Latest();
const adviceRequests = new Latest();

function rmse(t: Training, joint: string): string {
  const m = t.metrics?.test?.[joint];
  return m && typeof m === "object" ? `${m.rmse_deg.toFixed(2)}°` : "—";
}

function showTraining(t: Training): void {
  current = t;
  const active = ACTIVE.includes(t.status);
  $<HTMLButtonElement>("train-cancel").disabled = !active;
  $<HTMLButtonElement>("train-start").disabled = active;
  let text = `${t.id} · ${t.arch} (${t.inputs}) · ${t.status} · epoch ${t.epoch}`;
  if (t.error) text += ` — ${t.error}`;
  if (t.notes?.length) text += ` · ${t.notes.join("; ")}`;
  setStatus("train-status", text, t.status === "failed" ? "error" : t.status === "completed" ? "ok" : "");
  if (t.history.length) {
    loss.show(
      t.history.map((h) => h[0]),
      [
        { label: "train", values: t.history.map((h) => h[1]), points: false },
        { label: "validation", values: t.history.map((h) => h[2]), points: false },
      ],
    );
  }
  const table = $<HTMLTableElement>("train-metrics");
  if (t.metrics) {
    tableHead(table, ["held-out poses", "q1 RMSE", "q1 max", "q2 RMSE", "q2 max"]);
    fillTable(
      table,
      ["train", "validation", "test"].map((part) => {
        const m = t.metrics?.[part];
        const cells = [part];
        for (const joint of ["q1", "q2"]) cells.push(m ? `${m[joint].rmse_deg.toFixed(2)}°` : "—", m ? `${m[joint].max_error_deg.toFixed(2)}°` : "—");
        return { key: part, cells };
      }),
    );
  } else table.replaceChildren();
  if (t.status === "completed") {
    setLink("train-model", `/api/trainings/${t.id}/model`, `${t.id}.json`);
    const pts = t.test_poses;
    shared.config.joints.forEach((joint, j) => {
      const chart = j === 0 ? predQ1 : predQ2;
      chart.show(
        [{ label: `${joint.name}: predicted vs true`, x: pts.map((p) => p[j]), y: pts.map((p) => p[2 + j]), color: j === 0 ? "#1971c2" : "#2f9e44" }],
        [joint.min_deg - 10, joint.max_deg + 10],
        true,
      );
    });
  } else $("train-model").hidden = true;
}

export async function refreshTrainings(): Promise<void> {
  const list = await api.trainings();
  fillTable(
    $<HTMLTableElement>("trainings"),
    list.map((t) => ({
      key: t.id,
      cells: [t.id, t.run_id, `${t.arch} (${t.inputs})`, t.status, String(t.epoch), `${rmse(t, "q1")} / ${rmse(t, "q2")}`],
      selected: t.id === current?.id,
    })),
    (id) => void api.training(id).then(showTraining),
  );
}

async function refreshChoices(): Promise<void> {
  const runs = (await api.runs()).filter((r) => r.status === "completed");
  const runSelect = $<HTMLSelectElement>("train-run");
  fillSelect(runSelect, runs.map((r) => [r.id, `${r.id} (${r.poses_done} poses)`]), runSelect.value || runs[0]?.id);
  await refreshCalibrations();
}

async function refreshCalibrations(): Promise<void> {
  const run = $<HTMLSelectElement>("train-run").value;
  const newest = calibrationRequests.begin();
  const cals = run ? await api.calibrations(run) : [];
  if (!newest()) return; // the run changed meanwhile: its own request fills the list
  fillSelect(
    $<HTMLSelectElement>("train-cal"),
    [["", "none chosen: fit one from the run (full method) if the route needs it"], ...cals.map((c): [string, string] => [c.id, `${c.method} · ${c.id}`])],
    cals[0]?.id ?? "",
  );
  await refreshAdvice();
}

/** Before training: too few poses for the route, and a calibration to be fitted for it. */
async function refreshAdvice(): Promise<void> {
  const run = $<HTMLSelectElement>("train-run").value;
  const box = $("train-advice");
  const newest = adviceRequests.begin();
  if (!run) {
    box.hidden = true;
    return;
  }
  const arch = $<HTMLSelectElement>("train-arch").value as TrainRequest["arch"];
  const advice = await api.trainAdvice(run, arch, $<HTMLSelectElement>("train-inputs").value as TrainRequest["inputs"]);
  if (!newest()) return; // the run, route or inputs changed meanwhile: the newer answer stands
  const lines: string[] = [];
  if (advice.warning) lines.push(`Warning: ${advice.warning}.`);
  if (advice.needs_calibration && !$<HTMLSelectElement>("train-cal").value) lines.push("No calibration chosen: one will be fitted from the run with the full method and stored with it.");
  box.textContent = lines.join(" ");
  box.hidden = lines.length === 0;
  box.dataset.kind = advice.warning ? "warning" : "";
}

async function start(): Promise<void> {
  const run = $<HTMLSelectElement>("train-run").value;
  if (!run) {
    setStatus("train-status", "no completed run to train on: run a sweep first", "error");
    return;
  }
  try {
    const t = await api.train(run, {
      arch: $<HTMLSelectElement>("train-arch").value as TrainRequest["arch"],
      inputs: $<HTMLSelectElement>("train-inputs").value as TrainRequest["inputs"],
      calibration_id: $<HTMLSelectElement>("train-cal").value || null,
      max_epochs: Number($<HTMLInputElement>("train-epochs").value),
    });
    showTraining(t);
    void refreshTrainings();
  } catch (err) {
    setStatus("train-status", errorText(err), "error");
  }
}

/** A training document arrived (progress or stop): refresh the job it names. */
export function onTrainingDocument(doc: { kind: string; job_id?: string }): void {
  if (!current || doc.job_id !== current.id) return;
  void api.training(current.id).then((t) => {
    showTraining(t);
    if (doc.kind === "train_stop") void refreshTrainings();
  });
}

export function initTrainingPage(): void {
  loss = new LineChart($("plot-loss"), "Loss (scaled MSE)", "epoch", "loss", { logY: true });
  predQ1 = new ScatterChart($("plot-pred-q1"), "q1", "true (°)", "predicted (°)");
  predQ2 = new ScatterChart($("plot-pred-q2"), "q2", "true (°)", "predicted (°)");
  $("train-run").addEventListener("change", () => void refreshCalibrations());
  for (const id of ["train-arch", "train-inputs", "train-cal"]) $(id).addEventListener("change", () => void refreshAdvice());
  $("train-start").addEventListener("click", () => void start());
  $("train-cancel").addEventListener("click", () => {
    if (current) void api.cancelTraining(current.id).then(showTraining);
  });
  shared.on("runs", () => void refreshChoices());
}

export async function enterTrainingPage(): Promise<void> {
  await Promise.all([refreshChoices(), refreshTrainings()]);
}

// Typed calls to the imulab REST API; every error carries the server's message. The shapes
// are generated from the server's OpenAPI schema (api-types.ts, `make api-types`): none is
// copied by hand, so a changed route fails the type check here instead of in the browser.
import type { components } from "./api-types";

type Schemas = components["schemas"];

export type GridAxis = Schemas["GridAxis"];
export type SweepPlan = Schemas["SweepPlan"];
export type PlanInfo = Schemas["PresetPlan"];
export type PlanCheck = Schemas["PlanCheck"];
export type PlanPreview = Schemas["PlanPreview"];
export type OptimizedPlan = Schemas["OptimizedPlan"];
export type Optimization = Schemas["OptimizeDetail"];
export type Job = Schemas["SweepDetail"];
export type JobView = Schemas["JobView"];
export type Run = Schemas["RunView"];
export type CalibrationRow = Schemas["CalibrationRow"];
export type SensorCal = Schemas["SensorCalibration"];
export type QualityCheck = Schemas["GateCheck"];
export type Calibration = Schemas["Calibration"];
export type FitResult = Schemas["FitResult"];
export type Diagnostics = Schemas["Diagnostics"];
export type Training = Schemas["TrainDetail"];
export type ParameterPoint = Schemas["ParameterPoint"];
export type History = Schemas["History"];
export type ServoHealth = Schemas["JointHealth"];
export type PortInfo = Schemas["PortView"];
export type RigInfo = Schemas["RigDescription"];
export type Rigs = Schemas["Rigs"];
export type InstalledMount = Schemas["InstalledMount"];
export type Faults = Schemas["Faults"];
export type RigHealth = Schemas["RigHealth"];
export type NoiseReport = Schemas["NoiseReportView"];
export type RigGeometry = Schemas["RigGeometry"];
export type TrainingAdvice = Schemas["TrainingAdviceView"];
export type ConnectRequest = Schemas["ConnectRequest"];
export type TrainRequest = Schemas["TrainRequest"];

/** A simulated run's truth: the part's exact calibration (an open document, not a model). */
export interface Truth {
  calibration: { accelerometer: SensorCal; gyroscope: SensorCal; magnetometer: SensorCal };
}

async function call<T>(method: string, path: string, body?: unknown): Promise<T> {
  const response = await fetch(path, {
    method,
    headers: body === undefined ? {} : { "Content-Type": "application/json" },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  const text = await response.text();
  const data = text ? JSON.parse(text) : null;
  if (!response.ok) throw new ApiError(response.status, detailText(data?.detail ?? text));
  return data as T;
}

/** The server's refusal in words; `status` keeps the HTTP code for code that needs it. */
export class ApiError extends Error {
  constructor(
    readonly status: number,
    message: string,
  ) {
    super(message);
  }
}

const FIELD_WORDS: Record<string, string> = { start_deg: "start", stop_deg: "stop", step_deg: "step", samples_per_pose: "samples per pose", settle_s: "settle", speed_rpm: "speed", hold_s: "hold" };

/** A request body's validation errors (FastAPI's list) as words naming each field:
 *  "q1 step: must be greater than 0". A union's other branches (a plan by name) are left out. */
function detailText(detail: unknown): string {
  if (typeof detail === "string") return detail;
  if (!Array.isArray(detail)) return JSON.stringify(detail);
  const errors = detail as { loc?: (string | number)[]; msg?: string }[];
  const named = errors.filter((e) => !(e.loc ?? []).includes("str"));
  return (named.length ? named : errors)
    .map((e) => {
      // the field's path, without the body, the union's branch and validator tags
      const loc = (e.loc ?? []).filter((part) => typeof part === "string" && !["body", "plan", "SweepPlan"].includes(part) && !/[[(]/.test(part));
      const field = loc.map((part) => FIELD_WORDS[String(part)] ?? String(part).replaceAll("_", " ")).join(" ");
      const msg = (e.msg ?? "not valid").replace(/^Input should be /, "must be ").replace(/^Value error, /, "");
      return field ? `${field}: ${msg}` : msg;
    })
    .join("; ");
}

export const api = {
  rigs: () => call<Rigs>("GET", "/api/rigs"),
  ports: () => call<PortInfo[]>("GET", "/api/ports"),
  connect: (body: Partial<ConnectRequest>) => call<RigInfo>("POST", "/api/rig/connect", body),
  disconnect: () => call<unknown>("POST", "/api/rig/disconnect"),
  health: () => call<Schemas["ServoHealth"]>("GET", "/api/rig/health"),
  jog: (q1_deg: number, q2_deg: number) => call<unknown>("POST", "/api/rig/jog", { q1_deg, q2_deg }),
  torque: (enabled: boolean) => call<unknown>("POST", "/api/rig/torque", { enabled }),
  mount: () => call<InstalledMount>("GET", "/api/rig/mount"),
  declareMount: (mount: number) => call<InstalledMount>("POST", "/api/rig/mount", { mount }),
  faults: () => call<Faults>("GET", "/api/rig/faults"),
  rigCalibration: () => call<RigHealth>("GET", "/api/rig/calibration"),
  injectFault: (fault: string) => call<Faults>("POST", "/api/rig/faults", { fault }),
  clearFaults: () => call<Faults>("DELETE", "/api/rig/faults"),
  plans: () => call<Record<string, PlanInfo>>("GET", "/api/plans"),
  preview: (plan: SweepPlan) => call<PlanPreview>("POST", "/api/plans/preview", { plan }),
  clearPreview: () => call<unknown>("DELETE", "/api/plans/preview"),
  optimize: (request: { budget_s?: number; target_deg?: number; mounts?: number }) => call<Optimization>("POST", "/api/plans/optimize", request),
  optimization: (id: string) => call<Optimization>("GET", `/api/plans/optimize/${id}`),
  methods: () => call<string[]>("GET", "/api/methods"),
  viz: () => call<{ port: number | null; path: string | null }>("GET", "/api/viz"),
  startSweep: (plan: string | SweepPlan, mounts: number) => call<Job>("POST", "/api/sweeps", { plan, mounts }),
  startAdaptive: (adaptive: { budget_s: number; target_deg: number | null }, mounts: number) => call<Job>("POST", "/api/sweeps", { adaptive, mounts }),
  sweeps: () => call<Job[]>("GET", "/api/sweeps"),
  sweep: (id: string) => call<Job>("GET", `/api/sweeps/${id}`),
  sweepPoses: (id: string) => call<[number, number, number, number][]>("GET", `/api/sweeps/${id}/poses`),
  pause: (id: string) => call<Job>("POST", `/api/sweeps/${id}/pause`),
  resume: (id: string) => call<Job>("POST", `/api/sweeps/${id}/resume`),
  abort: (id: string) => call<Job>("DELETE", `/api/sweeps/${id}`),
  remounted: (id: string) => call<Job>("POST", `/api/sweeps/${id}/remounted`),
  runs: (filter: { rig?: string; device?: string } = {}) => {
    const query = new URLSearchParams(Object.entries(filter).filter(([, v]) => v) as [string, string][]).toString();
    return call<Run[]>("GET", query ? `/api/runs?${query}` : "/api/runs");
  },
  truth: (runId: string) => call<Truth>("GET", `/api/runs/${runId}/truth`),
  noise: (runId: string) => call<NoiseReport>("GET", `/api/runs/${runId}/noise`),
  calibrations: (runId?: string) =>
    call<CalibrationRow[]>("GET", runId ? `/api/calibrations?run_id=${encodeURIComponent(runId)}` : "/api/calibrations"),
  calibration: (id: string) => call<Calibration>("GET", `/api/calibrations/${id}`),
  diagnostics: (id: string) => call<Diagnostics>("GET", `/api/calibrations/${id}/diagnostics`),
  fit: (runId: string, method: string, joint: { with_runs?: string[]; mounts?: "auto" | "same" | "new" } = {}) =>
    call<FitResult>("POST", `/api/runs/${runId}/fit`, { method, ...joint }),
  activate: (calId: string) => call<{ id: string }>("POST", `/api/calibrations/${calId}/activate`),
  train: (runId: string, body: Partial<TrainRequest>) => call<Training>("POST", `/api/runs/${runId}/train`, body),
  trainAdvice: (runId: string, arch: string, inputs: string) =>
    call<TrainingAdvice>("GET", `/api/runs/${runId}/train/advice?arch=${encodeURIComponent(arch)}&inputs=${encodeURIComponent(inputs)}`),
  trainings: () => call<Training[]>("GET", "/api/trainings"),
  training: (id: string) => call<Training>("GET", `/api/trainings/${id}`),
  cancelTraining: (id: string) => call<Training>("DELETE", `/api/trainings/${id}`),
  history: () => call<History>("GET", "/api/history"),
};

export function wsUrl(path: string): string {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  return `${scheme}://${location.host}${path}`;
}

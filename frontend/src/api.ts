// Typed calls to the imulab REST API; every error carries the server's message. Paths, path and
// query parameters, request bodies and responses all come from the server's OpenAPI schema
// (api-types.ts, `make api-types`) through openapi-fetch: none is written by hand, so a changed
// route fails the type check here instead of in the browser.
import createClient from "openapi-fetch";
import type { components, paths } from "./api-types";

type Schemas = components["schemas"];

export type GridAxis = Schemas["GridAxis"];
export type SweepPlan = Schemas["SweepPlan"];
export type PlanInfo = Schemas["PresetPlan"];
export type PlanCheck = Schemas["PlanCheck"];
export type PlanPreview = Schemas["PlanPreview"];
export type OptimizedPlan = Schemas["OptimizedPlan"];
export type Optimization = Schemas["OptimizeDetail"];
export type BagImport = Schemas["ImportDetail"];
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
export type RigConfig = Schemas["RigConfig"];
export type InstalledMount = Schemas["InstalledMount"];
export type Faults = Schemas["Faults"];
export type RigHealth = Schemas["RigHealth"];
export type NoiseReport = Schemas["NoiseReportView"];
export type NoiseJob = Schemas["NoiseDetail"];
export type RigGeometry = Schemas["RigGeometry"];
export type TrainingAdvice = Schemas["TrainingAdviceView"];
export type ConnectRequest = Schemas["ConnectRequest"];
export type TrainRequest = Schemas["TrainRequest"];

/** A simulated run's truth: the part's exact calibration, its mounts, the field, the rig as built. */
export type Truth = Schemas["GroundTruth"];

const client = createClient<paths>();

/** The server's refusal in words; `status` keeps the HTTP code for code that needs it. */
export class ApiError extends Error {
  constructor(
    readonly status: number,
    message: string,
  ) {
    super(message);
  }
}

/** A request body as the route declares it. */
type Body<P extends keyof paths, M extends keyof paths[P]> = paths[P][M] extends { requestBody?: { content: { "application/json": infer B } } } ? B : never;

/** A body that leaves out what the server defaults: the generated schema (one per model, for
 *  requests and answers alike) lists a defaulted field as required. `K`: the fields that are. */
type Defaulted<B, K extends keyof B = never> = Partial<B> & Pick<B, K>;
const defaulted = <B, K extends keyof B = never>(body: Defaulted<B, K>): B => body as B;

/** A call's data (as the route's named schema `T`: openapi-fetch's own data type widens
 *  tuples to arrays), or its refusal thrown as an ApiError naming the server's reason. */
async function unwrap<T>(call: Promise<{ data?: unknown; error?: unknown; response: Response }>): Promise<T> {
  const { data, error, response } = await call;
  if (!response.ok) {
    const detail = typeof error === "object" && error !== null && "detail" in error ? error.detail : error;
    throw new ApiError(response.status, detailText(detail ?? response.statusText));
  }
  return data as T;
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

const run = (run_id: string) => ({ params: { path: { run_id } } });
const job = (job_id: string) => ({ params: { path: { job_id } } });
const cal = (cal_id: string) => ({ params: { path: { cal_id } } });

type Viz = { port: number | null; path: string | null };
type Pose = [number, number, number, number];
type OptimizeBody = Body<"/api/plans/optimize", "post">;
type SweepBody = Body<"/api/sweeps", "post">;
type FitBody = Body<"/api/runs/{run_id}/fit", "post">;
type Adaptive = NonNullable<SweepBody["adaptive"]>;
export type TrainBody = Defaulted<Body<"/api/runs/{run_id}/train", "post">, "arch" | "inputs">;

export const api = {
  rigs: () => unwrap<Rigs>(client.GET("/api/rigs")),
  ports: () => unwrap<PortInfo[]>(client.GET("/api/ports")),
  connect: (body: Defaulted<ConnectRequest>) => unwrap<RigInfo>(client.POST("/api/rig/connect", { body: defaulted(body) })),
  disconnect: () => unwrap<unknown>(client.POST("/api/rig/disconnect")),
  health: () => unwrap<Schemas["ServoHealth"]>(client.GET("/api/rig/health")),
  jog: (q1_deg: number, q2_deg: number) => unwrap<unknown>(client.POST("/api/rig/jog", { body: { q1_deg, q2_deg } })),
  torque: (enabled: boolean) => unwrap<unknown>(client.POST("/api/rig/torque", { body: { enabled } })),
  mount: () => unwrap<InstalledMount>(client.GET("/api/rig/mount")),
  declareMount: (mount: number) => unwrap<InstalledMount>(client.POST("/api/rig/mount", { body: { mount } })),
  faults: () => unwrap<Faults>(client.GET("/api/rig/faults")),
  rigCalibration: () => unwrap<RigHealth>(client.GET("/api/rig/calibration")),
  injectFault: (fault: string) => unwrap<Faults>(client.POST("/api/rig/faults", { body: { fault } })),
  clearFaults: () => unwrap<Faults>(client.DELETE("/api/rig/faults")),
  plans: () => unwrap<Record<string, PlanInfo>>(client.GET("/api/plans")),
  preview: (plan: SweepPlan) => unwrap<PlanPreview>(client.POST("/api/plans/preview", { body: { plan } })),
  clearPreview: () => unwrap<unknown>(client.DELETE("/api/plans/preview")),
  optimize: (request: Defaulted<OptimizeBody>) => unwrap<Optimization>(client.POST("/api/plans/optimize", { body: defaulted(request) })),
  optimization: (id: string) => unwrap<Optimization>(client.GET("/api/plans/optimize/{job_id}", job(id))),
  bagImport: (id: string) => unwrap<BagImport>(client.GET("/api/runs/rosbag/{job_id}", job(id))),
  cancelJob: (id: string) => unwrap<JobView>(client.DELETE("/api/jobs/{job_id}", job(id))),
  methods: () => unwrap<string[]>(client.GET("/api/methods")),
  viz: () => unwrap<Viz>(client.GET("/api/viz")),
  startSweep: (plan: string | SweepPlan, mounts: number) =>
    unwrap<Job>(client.POST("/api/sweeps", { body: defaulted<SweepBody>({ plan, mounts }) })),
  startAdaptive: (adaptive: Defaulted<Adaptive, "budget_s">, mounts: number) =>
    unwrap<Job>(client.POST("/api/sweeps", { body: defaulted<SweepBody>({ adaptive: defaulted(adaptive), mounts }) })),
  sweeps: () => unwrap<Job[]>(client.GET("/api/sweeps")),
  sweep: (id: string) => unwrap<Job>(client.GET("/api/sweeps/{job_id}", job(id))),
  sweepPoses: (id: string) => unwrap<Pose[]>(client.GET("/api/sweeps/{job_id}/poses", job(id))),
  pause: (id: string) => unwrap<Job>(client.POST("/api/sweeps/{job_id}/pause", job(id))),
  resume: (id: string) => unwrap<Job>(client.POST("/api/sweeps/{job_id}/resume", job(id))),
  abort: (id: string) => unwrap<Job>(client.DELETE("/api/sweeps/{job_id}", job(id))),
  remounted: (id: string) => unwrap<Job>(client.POST("/api/sweeps/{job_id}/remounted", job(id))),
  runs: (filter: { rig?: string; device?: string } = {}) => {
    const query = Object.fromEntries(Object.entries(filter).filter(([, v]) => v));
    return unwrap<Run[]>(client.GET("/api/runs", { params: { query } }));
  },
  truth: (runId: string) => unwrap<Truth>(client.GET("/api/runs/{run_id}/truth", run(runId))),
  noise: (runId: string) => unwrap<NoiseReport>(client.GET("/api/runs/{run_id}/noise", run(runId))),
  startNoise: (runId: string) => unwrap<NoiseJob>(client.POST("/api/runs/{run_id}/noise", run(runId))),
  noiseJob: (id: string) => unwrap<NoiseJob>(client.GET("/api/noise/{job_id}", job(id))),
  calibrations: (runId?: string) =>
    unwrap<CalibrationRow[]>(client.GET("/api/calibrations", { params: { query: runId ? { run_id: runId } : {} } })),
  calibration: (id: string) => unwrap<Calibration>(client.GET("/api/calibrations/{cal_id}", cal(id))),
  diagnostics: (id: string) => unwrap<Diagnostics>(client.GET("/api/calibrations/{cal_id}/diagnostics", cal(id))),
  fit: (runId: string, method: string, joint: Pick<Partial<FitBody>, "with_runs" | "mounts"> = {}) =>
    unwrap<FitResult>(client.POST("/api/runs/{run_id}/fit", { ...run(runId), body: defaulted<FitBody, "method">({ method, ...joint }) })),
  activate: (calId: string) => unwrap<{ id: string }>(client.POST("/api/calibrations/{cal_id}/activate", cal(calId))),
  train: (runId: string, body: TrainBody) =>
    unwrap<Training>(client.POST("/api/runs/{run_id}/train", { ...run(runId), body: defaulted<Body<"/api/runs/{run_id}/train", "post">, "arch" | "inputs">(body) })),
  trainAdvice: (runId: string, arch: TrainRequest["arch"], inputs: TrainRequest["inputs"]) =>
    unwrap<TrainingAdvice>(client.GET("/api/runs/{run_id}/train/advice", { params: { path: { run_id: runId }, query: { arch, inputs } } })),
  trainings: () => unwrap<Training[]>(client.GET("/api/trainings")),
  training: (id: string) => unwrap<Training>(client.GET("/api/trainings/{job_id}", job(id))),
  cancelTraining: (id: string) => unwrap<Training>(client.DELETE("/api/trainings/{job_id}", job(id))),
  history: () => unwrap<History>(client.GET("/api/history")),
};

export function wsUrl(path: string): string {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  return `${scheme}://${location.host}${path}`;
}

// Typed calls to the imulab REST API; every error carries the server's message.

export interface GridAxis {
  start_deg: number;
  stop_deg: number;
  step_deg: number;
}

export interface SweepPlan {
  name: string;
  q1: GridAxis;
  q2: GridAxis;
  samples_per_pose: number;
  settle_s: number;
  speed_rpm: number;
  serpentine: boolean;
  mounts: number;
}

export interface PlanInfo extends SweepPlan {
  poses: number;
}

export interface PlanCheck {
  poses: number;
  duration_s: number;
  std: Record<string, number>;
  gyroscope: { bias_std_dps: number; matrix_std: number[][] };
  observability: Record<string, { parameters: number; rank: number; condition: number | null; undetermined: string[] }>;
  notes: string[];
}

export interface PlanPreview {
  plan: SweepPlan;
  poses: [number, number, number][];
  check: PlanCheck;
}

export interface Job {
  id: string;
  run_id: string;
  status: string;
  state: string;
  plan: SweepPlan;
  poses_done: number;
  poses_total: number;
  remount: { mount: number; instruction: string } | null;
  fault: string | null;
  exit_status: string | null;
  reason: string;
  pose: number | null;
  phase: string;
  failed_poses: number[];
}

export interface Run {
  id: string;
  status: string;
  poses_done: number;
  poses_total: number;
  created: number;
  has_truth: boolean;
  rig: Record<string, unknown>;
  plan: SweepPlan;
}

export interface CalibrationRow {
  id: string;
  run_id: string;
  method: string;
  created: number;
}

export interface SensorCal {
  unit: string;
  bias: number[];
  matrix: number[][];
  bias_std?: number[];
  matrix_std?: number[][];
}

export interface QualityCheck {
  value: number;
  limit: number;
  pass: boolean;
}

export interface Calibration {
  accelerometer: SensorCal;
  gyroscope: SensorCal;
  magnetometer: SensorCal;
  method?: string;
  device?: string;
  report?: {
    accelerometer_norm_residual_mg_rms: number;
    magnetometer_norm_residual_uT_rms?: number;
    field_magnitude_uT?: number;
    poses: number;
    notes: string[];
    quality?: Record<string, { pass: boolean; checks: Record<string, QualityCheck> }>;
  };
}

export interface Truth {
  calibration: { accelerometer: SensorCal; gyroscope: SensorCal; magnetometer: SensorCal };
}

export interface FitResult {
  id: string;
  job_id: string;
  run_id: string;
  method: string;
  calibration: Calibration;
}

export interface Diagnostics {
  poses: number[];
  mount: number[];
  acc_norm_residual_mg: number[];
  mag_norm_residual_uT?: number[];
  mag_raw_uT?: number[][];
  mag_cal_uT?: number[][];
  field_uT?: number;
  gyro_raw_dps: number[][] | null; // null: the part has no gyroscope
  gyro_cal_dps: number[][] | null;
  gravity_direction: number[][];
  coverage: { share_of_sphere: number; radius_deg: number; poses: number };
  summary: Record<string, number | number[]>;
}

export interface Training {
  id: string;
  run_id: string;
  arch: string;
  inputs: string;
  status: string;
  state: string;
  epoch: number;
  max_epochs: number;
  history: [number, number, number][];
  error: string | null;
  metrics: Record<string, Record<string, { rmse_deg: number; max_error_deg: number } | number>> | null;
  test_poses: number[][];
  notes?: string[];
  calibration_id?: string | null;
}

export interface ParameterPoint {
  value: number;
  std: number | null;
}

export interface History {
  devices: {
    device: string;
    method: string;
    calibrations: { id: string; run_id: string; created: number; parameters: Record<string, ParameterPoint> }[];
    drift: Record<string, { change: number; sigmas: number | null; determined?: boolean }>;
  }[];
  largest_drift_sigmas: number | null;
}

export interface ServoHealth {
  joint: string;
  servo_id: number;
  temperature_c: number;
  voltage_v: number;
  load: number;
  q_deg: number;
}

export interface PortInfo {
  device: string;
  stable_name: string;
  description: string;
  kind: string;
}

export type RigInfo = Record<string, unknown>;

export interface InstalledMount {
  mount: number;
  name: string;
}

export interface Faults {
  available: Record<string, string>;
  active: string[];
}

export interface TrainingAdvice {
  poses: number;
  recommended: number;
  needs_calibration: boolean;
  warning: string | null;
}

async function call<T>(method: string, path: string, body?: unknown): Promise<T> {
  const response = await fetch(path, {
    method,
    headers: body === undefined ? {} : { "Content-Type": "application/json" },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  const text = await response.text();
  const data = text ? JSON.parse(text) : null;
  if (!response.ok) {
    const detail = data && typeof data.detail === "string" ? data.detail : JSON.stringify(data?.detail ?? text);
    throw new Error(`${response.status}: ${detail}`);
  }
  return data as T;
}

export const api = {
  rigs: () =>
    call<{ kinds: Record<string, string>; config: { joints: { name: string; min_deg: number; max_deg: number }[]; mounts: { name: string }[] }; connected: RigInfo | null }>(
      "GET",
      "/api/rigs",
    ),
  ports: () => call<PortInfo[]>("GET", "/api/ports"),
  connect: (body: { kind: string; seed: number; speed: number; servo_port?: string; imu_port?: string }) =>
    call<RigInfo>("POST", "/api/rig/connect", body),
  disconnect: () => call<unknown>("POST", "/api/rig/disconnect"),
  health: () => call<{ joints: ServoHealth[] }>("GET", "/api/rig/health"),
  jog: (q1_deg: number, q2_deg: number) => call<unknown>("POST", "/api/rig/jog", { q1_deg, q2_deg }),
  torque: (enabled: boolean) => call<unknown>("POST", "/api/rig/torque", { enabled }),
  mount: () => call<InstalledMount>("GET", "/api/rig/mount"),
  declareMount: (mount: number) => call<InstalledMount>("POST", "/api/rig/mount", { mount }),
  faults: () => call<Faults>("GET", "/api/rig/faults"),
  injectFault: (fault: string) => call<Faults>("POST", "/api/rig/faults", { fault }),
  clearFaults: () => call<Faults>("DELETE", "/api/rig/faults"),
  plans: () => call<Record<string, PlanInfo>>("GET", "/api/plans"),
  preview: (plan: SweepPlan) => call<PlanPreview>("POST", "/api/plans/preview", { plan }),
  methods: () => call<string[]>("GET", "/api/methods"),
  viz: () => call<{ port: number | null; path: string | null }>("GET", "/api/viz"),
  startSweep: (plan: string | SweepPlan, mounts: number) => call<Job>("POST", "/api/sweeps", { plan, mounts }),
  sweeps: () => call<Job[]>("GET", "/api/sweeps"),
  sweep: (id: string) => call<Job>("GET", `/api/sweeps/${id}`),
  sweepPoses: (id: string) => call<[number, number, number, number][]>("GET", `/api/sweeps/${id}/poses`),
  pause: (id: string) => call<Job>("POST", `/api/sweeps/${id}/pause`),
  resume: (id: string) => call<Job>("POST", `/api/sweeps/${id}/resume`),
  abort: (id: string) => call<Job>("DELETE", `/api/sweeps/${id}`),
  remounted: (id: string) => call<Job>("POST", `/api/sweeps/${id}/remounted`),
  runs: () => call<Run[]>("GET", "/api/runs"),
  truth: (runId: string) => call<Truth>("GET", `/api/runs/${runId}/truth`),
  calibrations: (runId?: string) =>
    call<CalibrationRow[]>("GET", runId ? `/api/calibrations?run_id=${encodeURIComponent(runId)}` : "/api/calibrations"),
  calibration: (id: string) => call<Calibration>("GET", `/api/calibrations/${id}`),
  diagnostics: (id: string) => call<Diagnostics>("GET", `/api/calibrations/${id}/diagnostics`),
  fit: (runId: string, method: string) => call<FitResult>("POST", `/api/runs/${runId}/fit`, { method }),
  activate: (calId: string) => call<{ id: string }>("POST", `/api/calibrations/${calId}/activate`),
  train: (runId: string, body: { arch: string; inputs: string; calibration_id: string | null; max_epochs: number }) =>
    call<Training>("POST", `/api/runs/${runId}/train`, body),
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

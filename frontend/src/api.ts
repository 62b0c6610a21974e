// Typed calls to the imulab REST API; every error carries the server's message.

export interface PlanInfo {
  name: string;
  poses: number;
  samples_per_pose: number;
  settle_s: number;
  mounts: number;
}

export interface Job {
  id: string;
  run_id: string;
  state: string;
  poses_done: number;
  poses_total: number;
  remount: { mount: number; instruction: string } | null;
  fault: string | null;
  exit_status: string | null;
  reason: string;
}

export interface Run {
  id: string;
  status: string;
  poses_done: number;
  poses_total: number;
  created: number;
}

export interface SensorCal {
  unit: string;
  bias: number[];
  matrix: number[][];
  bias_std?: number[];
  matrix_std?: number[][];
}

export interface Calibration {
  accelerometer: SensorCal;
  gyroscope: SensorCal;
  magnetometer: SensorCal;
  report?: {
    accelerometer_norm_residual_mg_rms: number;
    magnetometer_norm_residual_uT_rms?: number;
    field_magnitude_uT?: number;
    poses: number;
    notes: string[];
    quality?: Record<string, { pass: boolean; checks: Record<string, { value: number; limit: number; pass: boolean }> }>;
  };
}

export interface FitResult {
  id: string;
  run_id: string;
  method: string;
  calibration: Calibration;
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
  rigs: () => call<{ kinds: Record<string, string>; connected: Record<string, unknown> | null }>("GET", "/api/rigs"),
  connect: (kind: string, seed: number, speed: number) =>
    call<Record<string, unknown>>("POST", "/api/rig/connect", { kind, seed, speed }),
  plans: () => call<Record<string, PlanInfo>>("GET", "/api/plans"),
  methods: () => call<string[]>("GET", "/api/methods"),
  viz: () => call<{ port: number | null }>("GET", "/api/viz"),
  startSweep: (plan: string, mounts: number) => call<Job>("POST", "/api/sweeps", { plan, mounts }),
  sweep: (id: string) => call<Job>("GET", `/api/sweeps/${id}`),
  pause: (id: string) => call<Job>("POST", `/api/sweeps/${id}/pause`),
  resume: (id: string) => call<Job>("POST", `/api/sweeps/${id}/resume`),
  abort: (id: string) => call<Job>("DELETE", `/api/sweeps/${id}`),
  remounted: (id: string) => call<Job>("POST", `/api/sweeps/${id}/remounted`),
  runs: () => call<Run[]>("GET", "/api/runs"),
  fit: (runId: string, method: string) => call<FitResult>("POST", `/api/runs/${runId}/fit`, { method }),
  activate: (calId: string) => call<{ id: string }>("POST", `/api/calibrations/${calId}/activate`),
};

export function wsUrl(path: string): string {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  return `${scheme}://${location.host}${path}`;
}

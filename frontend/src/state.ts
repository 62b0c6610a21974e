// What the pages share: the rig's config and connection, the sweep in hand, and events.
import type { Job, PlanInfo, RigConfig, RigInfo, SweepPlan } from "./api";

/** What the pages read of the rig's config (GET /api/rigs): its joints' ranges, its mounts. */
export type RigConfigView = Pick<RigConfig, "joints" | "mounts">;

type Listener = () => void;

class Shared {
  config: RigConfigView = { joints: [], mounts: [] };
  connected: RigInfo | null = null;
  plans: Record<string, PlanInfo> = {};
  /** A plan from the editor, offered on the sweep page as "custom". */
  customPlan: SweepPlan | null = null;
  job: Job | null = null;
  private listeners: Record<string, Listener[]> = {};

  on(event: "rig" | "job" | "runs" | "plans", fn: Listener): void {
    (this.listeners[event] ??= []).push(fn);
  }

  emit(event: "rig" | "job" | "runs" | "plans"): void {
    for (const fn of this.listeners[event] ?? []) fn();
  }

  get sweepActive(): boolean {
    const status = this.job?.status;
    return status === "queued" || status === "running" || status === "paused";
  }
}

export const shared = new Shared();

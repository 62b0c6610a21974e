// Results page, "fit with": further runs of the same IMU fitted jointly with the selected one,
// and how their mounts join (as the server recorded the IMU's mountings, all one, or apart).
import type { Run } from "../api";
import { $, fillSelect } from "../dom";

export type MountJoin = "auto" | "same" | "new";

/** The other runs of the selected run's device (completed ones), offered to fit with it. */
export function fillFitWith(runs: Run[], selected: string): void {
  const run = runs.find((r) => r.id === selected);
  const others = runs.filter((r) => r.id !== selected && r.status === "completed" && r.device_id === run?.device_id && r.plan?.hold_s == null);
  const select = $<HTMLSelectElement>("fit-with");
  fillSelect(select, others.map((r): [string, string] => [r.id, `${r.id} (${r.poses_done} poses)`]));
  $("fit-with-row").hidden = others.length === 0;
}

/** What the next fit joins: the runs chosen, and the mounts' rule. */
export function jointFit(): { with_runs: string[]; mounts: MountJoin } {
  const select = $<HTMLSelectElement>("fit-with");
  const chosen = [...select.selectedOptions].map((o) => o.value);
  return { with_runs: $("fit-with-row").hidden ? [] : chosen, mounts: $<HTMLSelectElement>("fit-mounts").value as MountJoin };
}

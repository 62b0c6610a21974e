// The websockets' messages: their shapes are the server's (server/messages.py, in the generated
// api-types.ts beside the HTTP answers); a guard for each drops and logs a malformed message
// instead of letting it throw inside a page's handler.
import type { components } from "./api-types";

type Schemas = components["schemas"];

/** The fused orientation as the live stream sends it (server/live_fusion.py): an orientation
 *  (the robust filter's with its σ parts and flags), or only a note saying why there is none. */
export type Fused = NonNullable<Schemas["LiveBatch"]["fused"]>;
export type FusionFlags = Schemas["FusionFlags"];

/** A reading a sensor did not give (a 6-axis IMU's magnetometer): null, a gap in the plot. */
export type Reading = number | null;

/** A batch on /ws/live (server/streams.py): rows [t, ax, ay, az, gx, gy, gz, mx, my, mz]. */
export type LiveBatch = Schemas["LiveBatch"];

/** A run or job document on /ws/documents (without its sample rows); run_id null: a job
 *  without a run. */
export type RunDocument = Schemas["DocumentMessage"];

type Fields = Record<string, unknown>;

const isObject = (v: unknown): v is Fields => typeof v === "object" && v !== null && !Array.isArray(v);
const isNumber = (v: unknown): v is number => typeof v === "number";
const isReading = (v: unknown): v is Reading => v === null || isNumber(v);
const isRows = (v: unknown, width: number, first: (v: unknown) => boolean = isReading): boolean =>
  Array.isArray(v) &&
  v.every((row) => Array.isArray(row) && row.length >= width && first(row[0]) && row.every(isReading));
const optional = (o: Fields, key: string, is: (v: unknown) => boolean): boolean => o[key] === undefined || is(o[key]);
const orNull = (is: (v: unknown) => boolean) => (v: unknown) => v === null || is(v);

function isFused(v: unknown): v is Fused {
  if (!isObject(v)) return false;
  const numbers = ["error_deg", "sigma_inclination_deg"].every((k) => optional(v, k, isNumber));
  const nullable = ["sigma_deg", "sigma_heading_deg"].every((k) => optional(v, k, orNull(isNumber)));
  const words = optional(v, "filter", (x) => typeof x === "string") && optional(v, "note", orNull((x) => typeof x === "string"));
  const wxyz = optional(v, "wxyz", (x) => Array.isArray(x) && x.length === 4 && x.every(isNumber));
  const flags = optional(v, "flags", (x) => isObject(x) && Object.values(x).every((f) => typeof f === "boolean"));
  return numbers && nullable && words && wxyz && flags;
}

export function isLiveBatch(v: unknown): v is LiveBatch {
  if (!isObject(v) || !isRows(v.samples, 10, isNumber) || !isNumber(v.skipped)) return false;
  const q = v.q === null || (Array.isArray(v.q) && v.q.length === 2 && v.q.every(isNumber));
  const calibrated = optional(v, "calibrated", (x) => isRows(x, 9) && (x as unknown[]).length === (v.samples as unknown[]).length);
  return q && calibrated && optional(v, "calibration", (x) => typeof x === "string") && optional(v, "temp_c", isNumber) && optional(v, "fused", isFused);
}

export function isRunDocument(v: unknown): v is RunDocument {
  const isString = (x: unknown) => typeof x === "string";
  return isObject(v) && isString(v.kind) && optional(v, "run_id", orNull(isString)) && optional(v, "job_id", isString);
}

/** The message's JSON if it parses and passes `guard`; otherwise undefined, and the console says
 *  why (the page carries on with the next message). */
export function parseMessage<T>(path: string, text: unknown, guard: (v: unknown) => v is T): T | undefined {
  let value: unknown;
  try {
    value = JSON.parse(String(text));
  } catch (err) {
    console.warn(`${path}: a message that is not JSON was dropped (${String(err)})`);
    return undefined;
  }
  if (guard(value)) return value;
  console.warn(`${path}: a malformed message was dropped`, value);
  return undefined;
}

// Rig page: connect simulated, emulated or real ports; servo health; jog; torque.
import { api, type RigInfo } from "../api";
import { $, errorText, fillSelect, fillTable, setStatus } from "../dom";
import { shared } from "../state";
import { initRigHealth } from "./rig-health";

const HEALTH_EVERY_MS = 2000;
const HOT_C = 65; // the AX-12A shuts down near 70 °C

/** The installed mount: what the server knows, and the operator's declaration. */
async function refreshMount(): Promise<void> {
  const select = $<HTMLSelectElement>("mount-select");
  if (!shared.connected) {
    $("mount-status").textContent = "No rig connected.";
    return;
  }
  try {
    const installed = await api.mount();
    $("mount-status").textContent = `The IMU is on mount ${installed.mount} (${installed.name}).`;
    $("mount-status").dataset.mount = String(installed.mount);
    if (document.activeElement !== select) select.value = String(installed.mount);
  } catch (err) {
    setStatus("mount-status", errorText(err), "error");
  }
}

async function declareMount(): Promise<void> {
  try {
    await api.declareMount(Number($<HTMLSelectElement>("mount-select").value));
    await refreshMount();
  } catch (err) {
    setStatus("mount-status", errorText(err), "error");
  }
}

/** Fault rehearsal: offered by simulated and emulated rigs only. */
async function refreshFaults(): Promise<void> {
  const panel = $("panel-faults");
  if (!shared.connected) {
    panel.hidden = true;
    return;
  }
  const faults = await api.faults();
  const names = Object.keys(faults.available);
  panel.hidden = names.length === 0;
  const select = $<HTMLSelectElement>("fault-select");
  if (select.options.length !== names.length) fillSelect(select, Object.entries(faults.available).map(([name, words]) => [name, `${name} — ${words}`]));
  showFaults(faults.active);
}

function showFaults(active: string[]): void {
  setStatus("fault-status", active.length ? `active: ${active.join(", ")}` : "no fault injected", active.length ? "error" : "ok");
}

async function faultCall(action: () => Promise<{ active: string[] }>): Promise<void> {
  try {
    showFaults((await action()).active);
  } catch (err) {
    setStatus("fault-status", errorText(err), "error");
  }
}

/** The form shows what is connected (after a reload too): its back-end, part and clock. */
function showForm(info: RigInfo): void {
  const extra = info as Record<string, unknown>;
  if (document.activeElement !== $("rig-speed") && info.clock_speed != null) $<HTMLInputElement>("rig-speed").value = String(info.clock_speed);
  if (typeof extra.seed === "number" && document.activeElement !== $("rig-seed")) $<HTMLInputElement>("rig-seed").value = String(extra.seed);
  const kind = $<HTMLSelectElement>("rig-kind");
  if ([...kind.options].some((o) => o.value === info.kind)) kind.value = info.kind;
}

/** A new clock speed applies at once: the simulated rig is connected again at it (the same
 *  part, on the same mount); refused during a sweep, and kept for Connect with none. */
async function applySpeed(): Promise<void> {
  const info = shared.connected;
  const speed = Number($<HTMLInputElement>("rig-speed").value);
  if (!info || info.clock_speed == null || speed === info.clock_speed || !(speed > 0)) return;
  if (shared.sweepActive) {
    setStatus("rig-info", `a sweep is running: clock × ${speed} applies once it ends (press Connect then)`, "error");
    return;
  }
  await connect();
}

export function showConnected(info: RigInfo | null): void {
  shared.connected = info;
  if (info) showForm(info);
  const pill = $("rig-status");
  pill.textContent = info ? `${info.kind} rig · ${info.rig}` : "no rig";
  pill.dataset.kind = info ? (info.error ? "error" : "ok") : "";
  $("rig-info").textContent = info
    ? `device ${info.device_id}, ${Number(info.sample_rate_hz).toFixed(1)} samples/s, clock × ${info.clock_speed ?? "∞"}` +
      (info.error ? ` — ${info.error}` : "")
    : "Not connected.";
  shared.emit("rig");
  void refreshMount();
  void refreshFaults().catch((err) => setStatus("fault-status", errorText(err), "error"));
}

async function connect(): Promise<void> {
  const kind = $<HTMLSelectElement>("rig-kind").value;
  const body: Parameters<typeof api.connect>[0] = {
    kind,
    seed: Number($<HTMLInputElement>("rig-seed").value),
    speed: Number($<HTMLInputElement>("rig-speed").value),
  };
  if (kind === "real") {
    body.servo_port = $<HTMLSelectElement>("servo-port").value;
    body.imu_port = $<HTMLSelectElement>("imu-port").value;
  }
  try {
    showConnected(await api.connect(body));
    void refreshHealth();
  } catch (err) {
    setStatus("rig-info", errorText(err), "error");
  }
}

async function refreshPorts(): Promise<void> {
  const ports = await api.ports();
  const options: [string, string][] = ports.map((p) => [p.stable_name, `${p.stable_name} — ${p.description}`]);
  if (options.length === 0) options.push(["", "no serial ports found"]);
  fillSelect($<HTMLSelectElement>("servo-port"), options);
  fillSelect($<HTMLSelectElement>("imu-port"), options, options[1]?.[0]);
}

let jogGoal: [number, number] | null = null; // the last Move's goal, until the arm is there
let jogEdited = false; // the operator moved a slider and has not pressed Move yet

/** The sliders follow the arm (unless the operator is choosing a goal); the status says
 *  when the last move got there. */
function followArm(joints: { q_deg: number }[]): void {
  if (!jogEdited) {
    joints.forEach((j, i) => {
      const slider = $<HTMLInputElement>(`jog-q${i + 1}`);
      if (document.activeElement === slider) return;
      slider.value = String(Math.round(j.q_deg));
      $(`jog-q${i + 1}-value`).textContent = slider.value;
    });
  }
  if (jogGoal && joints.length === 2 && joints.every((j, i) => Math.abs(j.q_deg - (jogGoal as [number, number])[i]) < 1)) {
    setStatus("jog-status", `at q1 = ${joints[0].q_deg.toFixed(1)}°, q2 = ${joints[1].q_deg.toFixed(1)}° (asked for ${jogGoal[0]}°, ${jogGoal[1]}°)`, "ok");
    jogGoal = null;
  }
}

async function refreshHealth(): Promise<void> {
  if (!shared.connected || shared.sweepActive || !isVisible()) return;
  try {
    const { joints, imu_corrupt_lines, imu_dropped_lines } = await api.health();
    followArm(joints);
    fillTable(
      $<HTMLTableElement>("health"),
      joints.map((j) => ({
        key: j.joint,
        cells: [j.joint, String(j.servo_id), `${j.q_deg.toFixed(1)}°`, `${j.temperature_c.toFixed(0)} °C`, `${j.voltage_v.toFixed(1)} V`, `${(100 * j.load).toFixed(0)} %`, String(j.retries)],
      })),
    );
    // transient faults ridden out since connecting: a count that keeps growing is a cable
    $("health-link").textContent = `since connecting: ${joints.reduce((n, j) => n + j.retries, 0)} servo status packets asked for again, ${imu_corrupt_lines} corrupt IMU lines skipped, ${imu_dropped_lines} lost`;
    const hot = joints.filter((j) => j.temperature_c >= HOT_C);
    setStatus("health-status", hot.length ? `${hot.map((j) => j.joint).join(", ")} running hot: let it cool before a sweep` : "", hot.length ? "error" : "ok");
    $("health-time").textContent = `read ${new Date().toLocaleTimeString()}`;
  } catch (err) {
    setStatus("health-status", errorText(err), "error");
  }
}

function isVisible(): boolean {
  return document.body.dataset.page === "rig";
}

function setUpJog(): void {
  shared.config.joints.forEach((joint, i) => {
    const slider = $<HTMLInputElement>(`jog-q${i + 1}`);
    slider.min = String(joint.min_deg);
    slider.max = String(joint.max_deg);
    slider.value = String((joint.min_deg + joint.max_deg) / 2);
    const show = () => ($(`jog-q${i + 1}-value`).textContent = slider.value);
    slider.addEventListener("input", () => {
      jogEdited = true;
      show();
    });
    show();
  });
}

async function rigCall(action: () => Promise<unknown>, done: string): Promise<void> {
  try {
    await action();
    setStatus("jog-status", done, "ok");
    setTimeout(() => void refreshHealth(), 500);
  } catch (err) {
    setStatus("jog-status", errorText(err), "error");
  }
}

function updateButtons(): void {
  const idle = shared.connected !== null && !shared.sweepActive;
  for (const id of ["jog", "torque-on", "torque-off", "mount-declare"]) $<HTMLButtonElement>(id).disabled = !idle;
  $<HTMLButtonElement>("disconnect").disabled = !shared.connected || shared.sweepActive;
  $<HTMLButtonElement>("connect").disabled = shared.sweepActive;
}

export function initRigPage(kinds: Record<string, string>): void {
  fillSelect($<HTMLSelectElement>("rig-kind"), Object.entries(kinds).map(([k, d]) => [k, `${k} — ${d}`]), "sim");
  $("rig-kind").addEventListener("change", () => {
    const real = $<HTMLSelectElement>("rig-kind").value === "real";
    $("real-options").hidden = !real;
    $("sim-options").hidden = real;
    if (real) void refreshPorts().catch((err) => setStatus("rig-info", errorText(err), "error"));
  });
  setUpJog();
  initRigHealth();
  fillSelect($<HTMLSelectElement>("mount-select"), shared.config.mounts.map((m, i): [string, string] => [String(i), `mount ${i} — ${m.name}`]));
  $("mount-declare").addEventListener("click", () => void declareMount());
  $("fault-inject").addEventListener("click", () => void faultCall(() => api.injectFault($<HTMLSelectElement>("fault-select").value)));
  $("fault-clear").addEventListener("click", () => void faultCall(api.clearFaults));
  shared.on("job", () => {
    if (!shared.sweepActive) void refreshMount(); // a sweep's remounts changed it
  });
  $("connect").addEventListener("click", () => void connect());
  $("rig-speed").addEventListener("change", () => void applySpeed());
  $("disconnect").addEventListener("click", () => void api.disconnect().then(() => showConnected(null)));
  $("jog").addEventListener("click", () => {
    const q1 = Number($<HTMLInputElement>("jog-q1").value);
    const q2 = Number($<HTMLInputElement>("jog-q2").value);
    jogEdited = false;
    jogGoal = [q1, q2];
    void rigCall(() => api.jog(q1, q2), `moving to q1 = ${q1}°, q2 = ${q2}°`);
  });
  $("torque-on").addEventListener("click", () => void rigCall(() => api.torque(true), "torque on: the servos hold"));
  $("torque-off").addEventListener("click", () => {
    jogGoal = null; // a freed arm goes nowhere
    void rigCall(() => api.torque(false), "torque off: the arm moves freely");
  });
  shared.on("rig", updateButtons);
  shared.on("job", updateButtons);
  setInterval(() => void refreshHealth(), HEALTH_EVERY_MS);
  updateButtons();
}

export { refreshHealth, refreshMount };

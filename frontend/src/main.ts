// The operator console: one page per step of the job, the 3D view beside the rig pages.
import { api, wsUrl, type Job } from "./api";
import { $ } from "./dom";
import { isLiveBatch, isRunDocument, parseMessage, type RunDocument } from "./messages";
import { enterHistoryPage, initHistoryPage } from "./pages/history";
import { initLivePage, onLive, resetLive } from "./pages/live";
import { initPlanPage } from "./pages/plan";
import { refreshRuns, initResultsPage } from "./pages/results";
import { initRigPage, refreshHealth, refreshMount, showConnected } from "./pages/rig";
import { initSweepPage, refreshJob, showJob } from "./pages/sweep";
import { enterTrainingPage, initTrainingPage, onTrainingDocument } from "./pages/training";
import { shared } from "./state";
import "./style.css";

const PAGES = ["rig", "plan", "sweep", "live", "results", "training", "history"];
const WITH_3D = new Set(["rig", "plan", "sweep", "live"]);

let shownPage: string | null = null;

function route(): void {
  const page = PAGES.includes(location.hash.slice(1)) ? location.hash.slice(1) : "rig";
  // a plan's preview (small axes at each pose) belongs to the Plan page: gone when leaving it
  if (page !== "plan" && shownPage !== page) void api.clearPreview().catch(() => undefined);
  shownPage = page;
  document.body.dataset.page = page;
  document.querySelectorAll<HTMLElement>(".page").forEach((el) => (el.hidden = el.dataset.page !== page));
  document.querySelectorAll<HTMLElement>("#tabs a").forEach((a) => a.classList.toggle("active", a.dataset.tab === page));
  document.body.classList.toggle("no-3d", !WITH_3D.has(page));
  // uPlot sizes itself on a resize; a page shown from hidden has just been resized.
  window.dispatchEvent(new Event("resize"));
  if (page === "rig") {
    void refreshHealth();
    void refreshMount();
  }
  if (page === "results") void refreshRuns();
  if (page === "training") void enterTrainingPage();
  if (page === "history") void enterHistoryPage();
}

/** A websocket whose messages reach `onMessage` once they pass `guard`; reopened when closed. */
function openSocket<T>(path: string, guard: (v: unknown) => v is T, onMessage: (message: T) => void): void {
  const ws = new WebSocket(wsUrl(path));
  ws.onmessage = (event) => {
    const message = parseMessage(path, event.data, guard);
    if (message !== undefined) onMessage(message);
  };
  ws.onclose = () => setTimeout(() => openSocket(path, guard, onMessage), 1000);
}

function onDocument(doc: RunDocument): void {
  if (doc.kind === "train" || doc.kind === "train_stop") onTrainingDocument(doc);
  else if (shared.job && doc.run_id === shared.job.id) void refreshJob();
}

async function init(): Promise<void> {
  const [rigs, plans, methods, viz, sweeps] = await Promise.all([api.rigs(), api.plans(), api.methods(), api.viz(), api.sweeps()]);
  shared.config = rigs.config;
  shared.plans = plans;
  initRigPage(rigs.kinds);
  initPlanPage();
  initSweepPage();
  initLivePage();
  initResultsPage(methods);
  initTrainingPage();
  initHistoryPage();
  // The 3D view comes through this server (its token and address), not viser's own port.
  if (viz.path !== null) $<HTMLIFrameElement>("viser").src = viz.path;
  // A new viser client starts at the server's framing camera: reloading it resets the view.
  $("view-reset").addEventListener("click", () => {
    const frame = $<HTMLIFrameElement>("viser");
    if (frame.src) frame.src = frame.src;
  });
  showConnected(rigs.connected);
  // Another browser (or this one, reloaded) may be watching a sweep already under way.
  const latest: Job | undefined = sweeps[sweeps.length - 1];
  if (latest) showJob(latest);
  shared.on("rig", () => {
    if (shared.connected) resetLive();
  });

  window.addEventListener("hashchange", route);
  route();
  openSocket("/ws/live?max_hz=100", isLiveBatch, onLive);
  openSocket("/ws/documents", isRunDocument, onDocument);
  setInterval(() => void refreshJob(), 1000);
  document.body.dataset.ready = "true";
}

void init();

// Live time-series plots (uPlot): one chart per sensor, three axes each, a sliding window.
import uPlot from "uplot";
import "uplot/dist/uPlot.min.css";

const COLORS = ["#d9480f", "#2f9e44", "#1971c2"];
const WINDOW_S = 10;
const MAX_POINTS = 4000;

export class LivePlot {
  private readonly plot: uPlot;
  private readonly t: number[] = [];
  private readonly axes: [number[], number[], number[]] = [[], [], []];

  constructor(container: HTMLElement, title: string, unit: string, labels: [string, string, string]) {
    const width = Math.max(320, container.clientWidth);
    this.plot = new uPlot(
      {
        title,
        width,
        height: 170,
        scales: { x: { time: false } },
        axes: [{ label: "sensor time (s)" }, { label: unit, size: 60 }],
        series: [{}, ...labels.map((label, i) => ({ label, stroke: COLORS[i], width: 1.25 }))],
        legend: { live: false },
      },
      [[], [], [], []],
      container,
    );
    new ResizeObserver(() => this.plot.setSize({ width: Math.max(320, container.clientWidth), height: 170 })).observe(container);
  }

  push(t: number, values: [number, number, number]): void {
    this.t.push(t);
    values.forEach((v, i) => this.axes[i].push(v));
    const cutoff = t - WINDOW_S;
    let drop = 0;
    while (drop < this.t.length && (this.t[drop] < cutoff || this.t.length - drop > MAX_POINTS)) drop++;
    if (drop > 0) {
      this.t.splice(0, drop);
      this.axes.forEach((a) => a.splice(0, drop));
    }
  }

  /** Clear the window (sensor time restarted, e.g. after reconnecting the rig). */
  reset(): void {
    this.t.length = 0;
    this.axes.forEach((a) => (a.length = 0));
  }

  get lastTime(): number | undefined {
    return this.t[this.t.length - 1];
  }

  redraw(): void {
    this.plot.setData([this.t, ...this.axes]);
  }
}

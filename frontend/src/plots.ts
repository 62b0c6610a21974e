// Plots on uPlot: live time series over a sliding window, line charts and scatter plots.
import uPlot from "uplot";
import "uplot/dist/uPlot.min.css";

export const COLORS = ["#d9480f", "#2f9e44", "#1971c2", "#ae3ec9", "#f08c00", "#0c8599"];
const MAX_POINTS = 4000;

function widthOf(container: HTMLElement, fallback: number): number {
  return Math.max(260, container.clientWidth || fallback);
}

const SQUARE_MAX = 420;

function fitToContainer(plot: uPlot, container: HTMLElement, height: number, square: boolean): void {
  new ResizeObserver(() => {
    const width = widthOf(container, plot.width);
    plot.setSize({ width: square ? Math.min(width, SQUARE_MAX) : width, height: square ? Math.min(width, SQUARE_MAX) : height });
  }).observe(container);
}

const LIVE_HEIGHT = 200;

/** The data's range padded by a tenth (never empty: one value, or a flat line, still gets
 *  an axis with ticks either side), for uPlot's `range`. */
function paddedRange(_u: uPlot, lo: number | null, hi: number | null): uPlot.Range.MinMax {
  if (lo === null || hi === null || !Number.isFinite(lo) || !Number.isFinite(hi)) return [-1, 1];
  const pad = Math.max(0.1 * (hi - lo), 0.02 * Math.max(Math.abs(lo), Math.abs(hi)), 1e-3);
  return [lo - pad, hi + pad];
}

/** Tick labels with as many decimals as the tick spacing needs (uPlot's would round 0.05 to 0). */
function tickLabels(u: uPlot, ticks: number[]): string[] {
  const step = ticks.length > 1 ? Math.abs(ticks[1] - ticks[0]) : 1;
  const decimals = Math.min(6, Math.max(0, -Math.floor(Math.log10(step || 1))));
  const labels = ticks.map((t) => t.toFixed(decimals));
  u.root.dataset.yTicks = labels.join(" "); // what the y axis reads, for a person or a test
  return labels;
}

export class LivePlot {
  private readonly plot: uPlot;
  private readonly t: number[] = [];
  private readonly axes: [(number | null)[], (number | null)[], (number | null)[]] = [[], [], []];
  windowS = 10;

  constructor(container: HTMLElement, title: string, unit: string, labels: [string, string, string]) {
    this.plot = new uPlot(
      {
        title,
        width: widthOf(container, 600),
        height: LIVE_HEIGHT,
        scales: { x: { time: false }, y: { range: paddedRange } },
        // a tick every 15 px at least: a small range (a gyroscope at rest) still gets several
        axes: [{ label: "sensor time (s)" }, { label: unit, size: 60, space: 15, values: tickLabels }],
        series: [{}, ...labels.map((label, i) => ({ label, stroke: COLORS[i], width: 1.25 }))],
        legend: { live: false },
      },
      [[], [], [], []],
      container,
    );
    fitToContainer(this.plot, container, LIVE_HEIGHT, false);
  }

  push(t: number, values: [number | null, number | null, number | null]): void {
    this.t.push(t);
    values.forEach((v, i) => this.axes[i].push(v));
    const cutoff = t - this.windowS;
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

export interface LineSeries {
  label: string;
  values: (number | null)[];
  color?: string;
  dash?: number[];
  points?: boolean;
  line?: boolean; // false: points only (measurements beside a fitted curve)
}

function logLabel(v: number): string {
  const exponent = Math.log10(Math.abs(v));
  const decade = Math.abs(exponent - Math.round(exponent)) < 1e-6;
  if (!decade) return v >= 0.01 ? String(v) : "";
  return exponent < -2 || exponent > 3 ? `1e${Math.round(exponent)}` : String(v);
}

/** A line chart over a shared x (pose index, epoch, time); replaced wholesale by `show`. */
export class LineChart {
  private plot: uPlot | null = null;

  constructor(
    private readonly container: HTMLElement,
    private readonly title: string,
    private readonly xLabel: string,
    private readonly yLabel: string,
    private readonly options: { logY?: boolean; logX?: boolean; timeX?: boolean; height?: number } = {},
  ) {}

  /** `xRange` fixes the x axis (a single calibration's date would otherwise span years). */
  show(x: number[], series: LineSeries[], xRange?: [number, number]): void {
    this.plot?.destroy();
    const height = this.options.height ?? 200;
    const xScale: uPlot.Scale = { time: this.options.timeX ?? false, ...(this.options.logX ? { distr: 3 } : {}) };
    if (xRange) Object.assign(xScale, { auto: false, range: xRange as uPlot.Range.MinMax });
    this.plot = new uPlot(
      {
        title: this.title,
        width: widthOf(this.container, 600),
        height,
        scales: { x: xScale, y: this.options.logY ? { distr: 3 } : { range: paddedRange } },
        axes: [
          { label: this.xLabel },
          // uPlot's own labels round small decades (1e-4 g) to 0 on a log axis, and small
          // steps (0.05 µT) to 0 on a linear one
          { label: this.yLabel, size: 70, space: 15, values: this.options.logY ? (_u: uPlot, ticks: number[]) => ticks.map(logLabel) : tickLabels },
        ],
        series: [
          { label: this.xLabel },
          ...series.map((s, i) => ({
            label: s.label,
            stroke: s.color ?? COLORS[i % COLORS.length],
            width: s.line === false ? 0 : 1.25,
            dash: s.dash,
            points: s.line === false ? { show: true, size: 6, fill: s.color } : { show: s.points ?? x.length < 60 },
          })),
        ],
      },
      [x, ...series.map((s) => s.values)] as uPlot.AlignedData,
      this.container,
    );
    fitToContainer(this.plot, this.container, height, false);
  }
}

export interface ScatterSeries {
  label: string;
  x: number[];
  y: number[];
  color?: string;
}

const pointsPath = uPlot.paths.points?.();
const linePath = uPlot.paths.linear?.();

/** A scatter plot of several clouds (uPlot's faceted mode: each cloud its own x and y, so
 *  points that share an x — a pose grid's columns — are all drawn), on equal axes when
 *  `square`. */
export class ScatterChart {
  private plot: uPlot | null = null;

  constructor(
    private readonly container: HTMLElement,
    private readonly title: string,
    private readonly xLabel: string,
    private readonly yLabel: string,
    private readonly square = true,
    private readonly height = 220,
  ) {}

  /** `range` sets both axes (equal scales); `yRange` overrides the y axis alone. */
  show(series: ScatterSeries[], range?: [number, number], diagonal = false, yRange?: [number, number]): void {
    this.plot?.destroy();
    const data: (number[][] | null)[] = [null, ...series.map((s) => [s.x, s.y])];
    if (diagonal && range) data.push([[range[0], range[1]], [range[0], range[1]]]);
    const width = Math.min(widthOf(this.container, 300), this.square ? SQUARE_MAX : Infinity);
    const padded = (values: number[]): uPlot.Range.MinMax => {
      const lo = Math.min(...values), hi = Math.max(...values);
      const pad = Math.max((hi - lo) * 0.06, Math.abs(hi) * 0.02, 1e-6);
      return [lo - pad, hi + pad];
    };
    const xs = series.flatMap((s) => s.x), ys = series.flatMap((s) => s.y);
    const xRange = range ?? (xs.length ? padded(xs) : [0, 1]);
    const yr = yRange ?? range ?? (ys.length ? padded(ys) : [0, 1]);
    const facets = [{ scale: "x", auto: false }, { scale: "y", auto: false }] as uPlot.Series.Facet[];
    this.plot = new uPlot(
      {
        mode: 2 as uPlot.Mode,
        title: this.title,
        width,
        height: this.square ? width : this.height,
        scales: { x: { time: false, auto: false, range: xRange as uPlot.Range.MinMax }, y: { auto: false, range: yr as uPlot.Range.MinMax } },
        axes: [{ label: this.xLabel }, { label: this.yLabel, size: 55 }],
        legend: { live: false },
        cursor: { drag: { x: false, y: false } },
        series: [
          {},
          ...series.map((s, i) => ({
            label: s.label,
            stroke: s.color ?? COLORS[i % COLORS.length],
            fill: s.color ?? COLORS[i % COLORS.length],
            paths: pointsPath,
            points: { show: false, size: 5, width: 0 },
            facets,
          })),
          ...(diagonal && range ? [{ label: "ideal", stroke: "#868e96", dash: [4, 4], paths: linePath, points: { show: false }, facets }] : []),
        ],
      },
      data as unknown as uPlot.AlignedData,
      this.container,
    );
    fitToContainer(this.plot, this.container, this.height, this.square);
    this.container.dataset.points = String(xs.length); // what is drawn, for a person or a test
  }
}

// Small DOM helpers shared by the pages.

export const $ = <T extends HTMLElement = HTMLElement>(id: string): T => {
  const el = document.getElementById(id);
  if (!el) throw new Error(`missing element #${id}`);
  return el as T;
};

/** The newest of a page's overlapping requests for one view. The network does not keep order:
 *  an answer to an older request (a run or route since changed) can arrive after the newer one's
 *  and would overwrite it. `begin()` returns a check that stays true only while no newer request
 *  has begun; a view writes its answer only if the check still holds. */
export class Latest {
  private count = 0;
  begin(): () => boolean {
    const mine = ++this.count;
    return () => mine === this.count;
  }
}

export function setStatus(id: string, text: string, kind: "ok" | "error" | "" = ""): void {
  const el = $(id);
  el.textContent = text;
  el.dataset.kind = kind;
}

/** An element with its class and data attributes, its children as nodes or text (text never
 *  parsed as HTML: server strings go in as text nodes). */
export function el<K extends keyof HTMLElementTagNameMap>(
  tag: K,
  props: { className?: string; data?: Record<string, string> } | null,
  ...children: (Node | string)[]
): HTMLElementTagNameMap[K] {
  const element = document.createElement(tag);
  if (props?.className) element.className = props.className;
  Object.assign(element.dataset, props?.data ?? {});
  element.append(...children);
  return element;
}

export function errorText(err: unknown): string {
  return err instanceof Error ? err.message : String(err);
}

export function fillSelect(select: HTMLSelectElement, options: [string, string][], selected?: string): void {
  select.replaceChildren(...options.map(([value, text]) => new Option(text, value, false, value === selected)));
}

/** A table body from rows of cell texts; `onClick` makes rows selectable by their key. */
export function fillTable(
  table: HTMLTableElement,
  rows: { key: string; cells: string[]; selected?: boolean }[],
  onClick?: (key: string) => void,
): void {
  const body = table.tBodies[0] ?? table.createTBody();
  body.replaceChildren(
    ...rows.map((r) => {
      const tr = document.createElement("tr");
      tr.dataset.key = r.key;
      if (r.selected) tr.className = "selected";
      for (const text of r.cells) {
        const td = document.createElement("td");
        td.textContent = text;
        tr.append(td);
      }
      if (onClick) tr.addEventListener("click", () => onClick(r.key));
      return tr;
    }),
  );
}

export function tableHead(table: HTMLTableElement, headers: string[]): void {
  const head = table.tHead ?? table.createTHead();
  const tr = document.createElement("tr");
  for (const h of headers) {
    const th = document.createElement("th");
    th.textContent = h;
    tr.append(th);
  }
  head.replaceChildren(tr);
}

export function setLink(id: string, href: string, name: string): void {
  const link = $<HTMLAnchorElement>(id);
  link.href = href;
  link.download = name;
  link.hidden = false;
}

export const fmt = (v: number, digits = 4): string => v.toFixed(digits);

export function timeOf(epochS: number): string {
  return new Date(epochS * 1000).toLocaleString();
}

// The farm's event stream (GET /api/v1/events, Server-Sent Events) read with the generated
// client and the Authorization header (EventSource cannot send one), so no token goes into a
// URL.  One connection per tab; pages add listeners.  Reconnects with Last-Event-ID.
import { api, token } from "./client";

export interface FarmEvent {
  seq: number;
  kind: string;
  ts: string;
  bake_id?: string;
  job_id?: string;
  worker_id?: string;
  [k: string]: unknown;
}

type Listener = (e: FarmEvent) => void;
const listeners = new Set<Listener>();
let statusText = "live: off";
const statusListeners = new Set<(s: string) => void>();

export function onFarmEvent(fn: Listener): () => void {
  listeners.add(fn);
  return () => listeners.delete(fn);
}

export function onLiveStatus(fn: (s: string) => void): () => void {
  statusListeners.add(fn);
  fn(statusText);
  return () => statusListeners.delete(fn);
}

function setStatus(s: string) {
  statusText = s;
  for (const fn of statusListeners) fn(s);
}

let lastId = "";
let controller: AbortController | null = null;

function dispatch(block: string) {
  let event = "message";
  const data: string[] = [];
  for (const line of block.split("\n")) {
    if (line.startsWith(":")) continue;
    const i = line.indexOf(":");
    const field = i < 0 ? line : line.slice(0, i);
    const value = i < 0 ? "" : line.slice(i + 1).replace(/^ /, "");
    if (field === "event") event = value;
    else if (field === "data") data.push(value);
    else if (field === "id") lastId = value;
  }
  if (!data.length) return;
  let parsed: FarmEvent;
  try {
    parsed = JSON.parse(data.join("\n")) as FarmEvent;
  } catch {
    return;
  }
  parsed.kind = parsed.kind ?? event;
  if (event === "hello") {
    setStatus("live: on");
    return;
  }
  for (const fn of listeners) fn(parsed);
}

async function connectOnce(signal: AbortSignal): Promise<"retry" | "refused"> {
  const headers: Record<string, string> = {};
  if (lastId) headers["Last-Event-ID"] = lastId;
  const { data, error, response } = await api.GET("/api/v1/events", { parseAs: "stream", headers, signal });
  if (response.status === 401 || response.status === 403) {
    setStatus(`live: off (token refused: ${response.status})`);
    void error;
    return "refused";
  }
  if (!response.ok || !data) return "retry";
  const reader = data.pipeThrough(new TextDecoderStream()).getReader();
  let buf = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return "retry";
    buf += value.replace(/\r\n?/g, "\n");
    let cut: number;
    while ((cut = buf.indexOf("\n\n")) >= 0) {
      dispatch(buf.slice(0, cut));
      buf = buf.slice(cut + 2);
    }
  }
}

async function loop(signal: AbortSignal) {
  let delay = 500;
  while (!signal.aborted) {
    if (!token.get()) {
      setStatus("live: off (enter a token)");
      return;
    }
    setStatus("live: connecting");
    let outcome: "retry" | "refused" = "retry";
    try {
      outcome = await connectOnce(signal);
      delay = 500;
    } catch {
      if (signal.aborted) return;
    }
    if (outcome === "refused") return;
    setStatus("live: reconnecting");
    await new Promise((r) => setTimeout(r, delay));
    delay = Math.min(delay * 2, 10000);
  }
}

/** (Re)start the stream with the current token. */
export function startLive() {
  controller?.abort();
  controller = new AbortController();
  void loop(controller.signal);
}

// The typed API client: openapi-fetch over the types openapi-typescript generates from
// services/openapi.yaml at build time (src/api/schema.d.ts, never edited by hand).
import createClient, { type Middleware } from "openapi-fetch";
import type { components, paths } from "./schema";

export type Schemas = components["schemas"];
export type Bake = Schemas["BakePublic"];
export type BakeDetail = Schemas["BakeDetail"];
export type Job = Schemas["JobPublic"];
export type Worker = Schemas["WorkerPublic"];

const KEY = "bakefarm.token";

// The token lives in this tab's sessionStorage only: never in the page, a URL or a log.
export const token = {
  get: (): string => sessionStorage.getItem(KEY) ?? "",
  set(t: string) {
    if (t) sessionStorage.setItem(KEY, t);
    else sessionStorage.removeItem(KEY);
    window.dispatchEvent(new Event("bakefarm-token"));
  },
};

const auth: Middleware = {
  onRequest({ request }) {
    const t = token.get();
    if (t && !request.headers.has("Authorization")) request.headers.set("Authorization", `Bearer ${t}`);
    return request;
  },
};

export const api = createClient<paths>({ baseUrl: window.location.origin });
api.use(auth);

/** The one-line reason of an error answer (a problem+json `detail`), for the page. */
export function why(error: unknown, status?: number): string {
  if (error && typeof error === "object" && "detail" in error) return String((error as { detail: unknown }).detail);
  return status ? `HTTP ${status}` : String(error);
}

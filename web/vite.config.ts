import { defineConfig } from "vite";

// Built into web/dist by `make setup`; the scheduler serves it at / (services/bakefarm_service/web.py).
export default defineConfig({
  base: "/",
  build: { outDir: "dist", emptyOutDir: true, sourcemap: false, chunkSizeWarningLimit: 800 },
  server: { proxy: { "/api": "http://127.0.0.1:8600", "/metrics": "http://127.0.0.1:8600" } },
});

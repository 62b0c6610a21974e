# imulab server with the built frontend. Build: docker compose build
FROM node:20-bookworm-slim AS frontend
WORKDIR /src/frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci --no-audit --no-fund
COPY frontend/ ./
RUN npm run build

FROM python:3.11-slim-bookworm
WORKDIR /app
COPY pyproject.toml README.md ./
COPY backend/ backend/
RUN pip install --no-cache-dir .
COPY --from=frontend /src/frontend/dist /app/frontend/dist
# Serial devices (the servo bus and the IMU's Bluetooth/USB serial) need the dialout group.
RUN useradd --create-home --groups dialout imulab && mkdir -p /data && chown imulab /data
USER imulab
EXPOSE 8000
CMD ["imulab", "serve", "--host", "0.0.0.0", "--db", "/data/imulab.sqlite", "--frontend", "/app/frontend/dist"]

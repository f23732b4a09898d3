# DITTO Studio scaled out: API + web UI, PostgreSQL, Redis (Celery broker) and two job workers that
# share the database and the blob store (the `data` volume).
#   docker compose up --build        -> http://127.0.0.1:8000 (viewer on :8081)
# Validate without a daemon:  docker-compose config  (or: docker compose config)
version: "3.9"

x-ditto-env: &ditto-env
  DITTO_DATA_DIR: /data
  DITTO_DATABASE_URL: postgresql+psycopg://ditto:ditto@postgres:5432/ditto
  DITTO_JOB_BACKEND: celery
  DITTO_CELERY_BROKER_URL: redis://redis:6379/0
  DITTO_VIEWER_PORT: "8081"
  MUJOCO_GL: egl

services:
  postgres:
    image: postgres:16-alpine
    environment:
      POSTGRES_USER: ditto
      POSTGRES_PASSWORD: ditto
      POSTGRES_DB: ditto
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U ditto -d ditto"]
      interval: 5s
      timeout: 5s
      retries: 20
    restart: unless-stopped

  redis:
    image: redis:7-alpine
    command: ["redis-server", "--save", "", "--appendonly", "no"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  api:
    build: .
    image: ditto-studio:latest
    command: ["ditto", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]
    environment:
      <<: *ditto-env
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:8081:8081"
    volumes:
      - data:/data
    depends_on:
      postgres:
        condition: service_healthy
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/healthz"]
      interval: 10s
      timeout: 5s
      retries: 12
      start_period: 30s
    restart: unless-stopped

  worker-1:
    image: ditto-studio:latest
    command: ["ditto", "worker", "--data-dir", "/data", "--name", "worker-1@%h"]
    environment:
      <<: *ditto-env
    volumes:
      - data:/data
    depends_on:
      api:
        condition: service_healthy  # the API has migrated the database
    healthcheck: &worker-health
      test:
        - CMD
        - python
        - -c
        - "import sys; from server.jobs.celery_backend import make_celery; from server.settings import Settings; sys.exit(0 if make_celery(Settings()).control.ping(timeout=5) else 1)"
      interval: 30s
      timeout: 15s
      retries: 5
      start_period: 30s
    restart: unless-stopped

  worker-2:
    image: ditto-studio:latest
    command: ["ditto", "worker", "--data-dir", "/data", "--name", "worker-2@%h"]
    environment:
      <<: *ditto-env
    volumes:
      - data:/data
    depends_on:
      api:
        condition: service_healthy
    healthcheck: *worker-health
    restart: unless-stopped

volumes:
  pgdata:
  data:

# The scaled-out deployment: one API process, a pool of worker containers, one PostgreSQL.
#   docker compose -f docker/compose.yaml up --build --scale worker=2
# The API runs the migrations at start (`co2ta migrate`), then serves without embedded workers (it
# validates and stores submissions in two submission processes per core of its container);
# workers run `co2ta worker` against the same database. The signing key lives on a volume shared by
# the API (which publishes its public half at /api/v1/keys) and the workers (which sign).
x-co2ta: &co2ta
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment:
    CO2TA_DATABASE_URL: postgresql+psycopg://co2ta:co2ta@postgres:5432/co2ta
    CO2TA_SIGNING_KEY_PATH: /keys/signing-key.pem
    CO2TA_NOTIFY_URL: ${CO2TA_NOTIFY_URL:-}
  volumes:
    - keys:/keys
  depends_on:
    postgres:
      condition: service_healthy

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: co2ta
      POSTGRES_PASSWORD: co2ta
      POSTGRES_DB: co2ta
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U co2ta -d co2ta"]
      interval: 2s
      retries: 30

  api:
    <<: *co2ta
    command: ["sh", "-c", "co2ta migrate && exec co2ta serve --host 0.0.0.0 --port 8000 --concurrency 0"]
    ports:
      - "8000:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import httpx; httpx.get('http://127.0.0.1:8000/readyz').raise_for_status()"]
      interval: 5s
      retries: 20

  worker:
    <<: *co2ta
    command: ["co2ta", "worker"]
    environment:
      CO2TA_DATABASE_URL: postgresql+psycopg://co2ta:co2ta@postgres:5432/co2ta
      CO2TA_SIGNING_KEY_PATH: /keys/signing-key.pem
      CO2TA_NOTIFY_URL: ${CO2TA_NOTIFY_URL:-}
      CO2TA_WORKER_CONCURRENCY: ${CO2TA_WORKER_CONCURRENCY:-2}
    depends_on:
      api:
        condition: service_healthy
    stop_grace_period: 30s

volumes:
  pgdata:
  keys:

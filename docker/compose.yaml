# The scale-out topology: PostgreSQL (Optuna storage and MLflow backend), an MLflow
# tracking server with an artifact volume, a Ray head, scalable Ray workers, and a sweep.
#   cp docker/env.example docker/.env   # then set the password
#   docker compose -f docker/compose.yaml up -d --scale ray-worker=4
#   docker compose -f docker/compose.yaml run sweep
# Only the MLflow UI and the Ray dashboard are published, on 127.0.0.1.
name: lander

x-app: &app
  image: lander-studies:cpu
  build:
    context: ..
    dockerfile: docker/Dockerfile
  env_file: .env
  volumes:
    - ../studies/specs:/home/lander/specs:ro

services:
  postgres:
    image: postgres:16.4-bookworm
    env_file: .env
    environment:
      POSTGRES_USER: ${POSTGRES_USER}
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD}
      POSTGRES_DB: optuna
    volumes:
      - pgdata:/var/lib/postgresql/data
      - ./initdb:/docker-entrypoint-initdb.d:ro
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U $${POSTGRES_USER} -d optuna"]
      interval: 5s
      timeout: 5s
      retries: 20

  mlflow:
    <<: *app
    entrypoint: ["mlflow"]
    command:
      - server
      - --backend-store-uri
      - postgresql+psycopg://${POSTGRES_USER}:${POSTGRES_PASSWORD}@postgres:5432/mlflow
      - --artifacts-destination
      - /artifacts
      - --host
      - 0.0.0.0
      - --port
      - "5000"
      - --allowed-hosts
      - "mlflow,mlflow:5000,localhost,localhost:5000,127.0.0.1,127.0.0.1:5000"
    ports:
      - "127.0.0.1:5000:5000"
    volumes:
      - artifacts:/artifacts
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:5000/health')"]
      interval: 10s
      timeout: 5s
      retries: 20

  ray-head:
    <<: *app
    entrypoint: ["ray"]
    command: ["start", "--head", "--port=6379", "--dashboard-host=0.0.0.0", "--block"]
    ports:
      - "127.0.0.1:8265:8265"
    shm_size: 2gb
    healthcheck:
      test: ["CMD", "ray", "status", "--address=127.0.0.1:6379"]
      interval: 10s
      timeout: 10s
      retries: 20

  ray-worker:
    <<: *app
    entrypoint: ["ray"]
    command: ["start", "--address=ray-head:6379", "--block"]
    shm_size: 2gb
    depends_on:
      ray-head:
        condition: service_healthy

  sweep:
    <<: *app
    command:
      - sweep
      - /home/lander/specs/${SPEC:-quickstart.toml}
      - --storage
      - postgresql+psycopg://${POSTGRES_USER}:${POSTGRES_PASSWORD}@postgres:5432/optuna
      - --tracking-uri
      - http://mlflow:5000
      - --ray-address
      - ray-head:6379
    depends_on:
      postgres:
        condition: service_healthy
      mlflow:
        condition: service_healthy
      ray-head:
        condition: service_healthy
    profiles: ["sweep"]

volumes:
  pgdata:
  artifacts:

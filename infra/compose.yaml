# A multi-machine deployment of StylePredict's real parts (not runnable on the development
# machines, which have no Docker engine; see infra/README.md).
#
# Security model (infra/README.md, docs/RELIABILITY.md):
# - two networks: `backend` is internal (no route out, nothing published) and carries
#   PostgreSQL, MinIO, the Dask scheduler and its workers; `front` carries only the two UIs,
#   published on the host's loopback;
# - MLflow runs its basic-auth app, Prefect checks an API auth string, MinIO's root account
#   only creates the bucket and the application user, which is what MLflow uses;
# - every image is pinned to a release tag; the project's image runs as uid 10001;
# - Dask has no TLS here: the scheduler listens only on the internal `backend` network.
name: stylepredict

x-app: &app
  image: stylepredict:0.1.0          # build: docker build -t stylepredict:0.1.0 -f infra/Dockerfile .
  user: "10001:10001"
  environment: &app-env
    MLFLOW_TRACKING_URI: http://mlflow:5000
    MLFLOW_TRACKING_USERNAME: ${MLFLOW_USER:?set MLFLOW_USER}
    MLFLOW_TRACKING_PASSWORD: ${MLFLOW_PASSWORD:?set MLFLOW_PASSWORD}
    PREFECT_API_URL: http://prefect:4200/api
    PREFECT_API_AUTH_STRING: ${PREFECT_AUTH_STRING:?set PREFECT_AUTH_STRING (user:password)}
    STYLEPREDICT_DATA_DIR: /data/stylepredict
  volumes:
    - logs:/data/incoming-logs
    - data:/data/stylepredict
  networks: [backend]

services:
  postgres:
    image: postgres:16.6-bookworm
    environment:
      POSTGRES_USER: stylepredict
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
      POSTGRES_DB: mlflow
    volumes: [pg:/var/lib/postgresql/data, ./postgres-init.sql:/docker-entrypoint-initdb.d/init.sql:ro]
    networks: [backend]

  minio:                               # S3-compatible artifact store for MLflow
    image: minio/minio:RELEASE.2024-12-18T13-15-44Z
    command: server /data --address :9000 --console-address 127.0.0.1:9001
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:?set MINIO_ROOT_USER}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD}
    volumes: [artifacts:/data]
    networks: [backend]

  minio-init:                          # root account used once: bucket + application user
    image: minio/mc:RELEASE.2024-11-21T17-21-54Z
    depends_on: [minio]
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD}
      MINIO_APP_USER: ${MINIO_APP_USER:?set MINIO_APP_USER}
      MINIO_APP_PASSWORD: ${MINIO_APP_PASSWORD:?set MINIO_APP_PASSWORD}
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >
        until mc alias set root http://minio:9000 "$$MINIO_ROOT_USER" "$$MINIO_ROOT_PASSWORD"; do sleep 1; done &&
        mc mb --ignore-existing root/mlflow-artifacts &&
        mc admin user add root "$$MINIO_APP_USER" "$$MINIO_APP_PASSWORD" &&
        mc admin policy attach root readwrite --user "$$MINIO_APP_USER"
    networks: [backend]

  mlflow:
    <<: *app
    # the auth app's config (users in their own database, no permission by default) is
    # written at start because an .ini file cannot read the password from the environment
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >
        printf '[mlflow]\ndefault_permission = NO_PERMISSIONS\nadmin_username = admin\n%s\n%s\n'
        "database_uri = postgresql://stylepredict:$$POSTGRES_PASSWORD@postgres/mlflow_auth"
        "authorization_function = mlflow.server.auth:authenticate_request_basic_auth"
        > /tmp/mlflow-auth.ini &&
        exec mlflow server --app-name basic-auth --host 0.0.0.0 --port 5000 --workers 2
        --backend-store-uri "postgresql://stylepredict:$$POSTGRES_PASSWORD@postgres/mlflow"
        --artifacts-destination s3://mlflow-artifacts
        --allowed-hosts mlflow,mlflow:5000,localhost:5000,127.0.0.1:5000
    environment:
      MLFLOW_AUTH_CONFIG_PATH: /tmp/mlflow-auth.ini
      MLFLOW_AUTH_ADMIN_PASSWORD: ${MLFLOW_ADMIN_PASSWORD:?set MLFLOW_ADMIN_PASSWORD}
      MLFLOW_FLASK_SERVER_SECRET_KEY: ${MLFLOW_SECRET_KEY:?set MLFLOW_SECRET_KEY}
      # no job runner: StylePredict submits no MLflow jobs, and the runner's subprocesses run
      # user-supplied scorer code
      MLFLOW_SERVER_ENABLE_JOB_EXECUTION: "false"
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD}
      MLFLOW_S3_ENDPOINT_URL: http://minio:9000
      AWS_ACCESS_KEY_ID: ${MINIO_APP_USER}
      AWS_SECRET_ACCESS_KEY: ${MINIO_APP_PASSWORD}
    ports: ["127.0.0.1:5000:5000"]
    networks: [backend, front]
    depends_on: [postgres, minio-init]

  prefect:
    <<: *app
    command: prefect server start --host 0.0.0.0 --port 4200
    environment:
      PREFECT_API_DATABASE_CONNECTION_URL: postgresql+asyncpg://stylepredict:${POSTGRES_PASSWORD}@postgres/prefect
      PREFECT_SERVER_API_AUTH_STRING: ${PREFECT_AUTH_STRING}
      PREFECT_SERVER_ANALYTICS_ENABLED: "false"
    ports: ["127.0.0.1:4200:4200"]
    networks: [backend, front]
    depends_on: [postgres]

  worker:                              # runs the deployments of prefect.yaml (work pool "stylepredict")
    <<: *app
    command: prefect worker start --pool stylepredict --type process
    depends_on: [prefect, mlflow, dask-scheduler]

  dask-scheduler:                      # internal network only; dashboard not published
    <<: *app
    command: dask scheduler --host 0.0.0.0 --port 8786 --dashboard-address 127.0.0.1:8787

  dask-worker:
    <<: *app
    command: dask worker tcp://dask-scheduler:8786 --nthreads 1 --listen-address tcp://0.0.0.0:0
    deploy: { replicas: 4 }
    depends_on: [dask-scheduler]

networks:
  backend: { internal: true }
  front: {}

volumes: { pg: {}, artifacts: {}, logs: {}, data: {} }

# A multi-machine deployment of StylePredict's real parts (not runnable on the development
# machines, which have no Docker engine; see infra/README.md). Every service binds inside the
# compose network; only the UIs are published, on the host's loopback by default.
name: stylepredict

x-app: &app
  image: stylepredict:0.1.0          # build: docker build -t stylepredict:0.1.0 -f infra/Dockerfile .
  environment:
    MLFLOW_TRACKING_URI: http://mlflow:5000
    PREFECT_API_URL: http://prefect:4200/api
    STYLEPREDICT_DATA_DIR: /data/stylepredict
  volumes:
    - logs:/data/incoming-logs
    - data:/data/stylepredict

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: stylepredict
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
      POSTGRES_DB: mlflow
    volumes: [pg:/var/lib/postgresql/data, ./postgres-init.sql:/docker-entrypoint-initdb.d/init.sql:ro]

  minio:                               # S3-compatible artifact store for MLflow
    image: minio/minio:latest
    command: server /data --console-address :9001
    environment:
      MINIO_ROOT_USER: stylepredict
      MINIO_ROOT_PASSWORD: ${MINIO_PASSWORD:?set MINIO_PASSWORD}
    volumes: [artifacts:/data]

  mlflow:
    <<: *app
    command: >
      mlflow server --host 0.0.0.0 --port 5000 --workers 2
      --backend-store-uri postgresql://stylepredict:${POSTGRES_PASSWORD}@postgres/mlflow
      --artifacts-destination s3://mlflow-artifacts
      --allowed-hosts mlflow,mlflow:5000,localhost,127.0.0.1
    environment:
      MLFLOW_S3_ENDPOINT_URL: http://minio:9000
      AWS_ACCESS_KEY_ID: stylepredict
      AWS_SECRET_ACCESS_KEY: ${MINIO_PASSWORD}
    ports: ["127.0.0.1:5000:5000"]
    depends_on: [postgres, minio]

  prefect:
    <<: *app
    command: prefect server start --host 0.0.0.0 --port 4200
    environment:
      PREFECT_API_DATABASE_CONNECTION_URL: postgresql+asyncpg://stylepredict:${POSTGRES_PASSWORD}@postgres/prefect
      PREFECT_SERVER_ANALYTICS_ENABLED: "false"
    ports: ["127.0.0.1:4200:4200"]
    depends_on: [postgres]

  worker:                              # runs the deployments of prefect.yaml (work pool "stylepredict")
    <<: *app
    command: prefect worker start --pool stylepredict --type process
    depends_on: [prefect, mlflow, dask-scheduler]

  dask-scheduler:
    <<: *app
    command: dask scheduler --host 0.0.0.0 --port 8786 --dashboard-address :8787

  dask-worker:
    <<: *app
    command: dask worker tcp://dask-scheduler:8786 --nthreads 1
    deploy: { replicas: 4 }
    depends_on: [dask-scheduler]

volumes: { pg: {}, artifacts: {}, logs: {}, data: {} }

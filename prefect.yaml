# Work-pool deployment of StylePredict's scheduled flow, `prefect deploy` route
# (the others: `stylepredict serve FOLDER` and `stylepredict deploy FOLDER`; each route has its
# own deployment name, so none overwrites another). From the repository root of a clone:
#   infra/start-local.sh                      # MLflow + Prefect servers + a worker on pool "stylepredict"
#   export PREFECT_API_URL=http://127.0.0.1:4200/api
#   prefect deploy --all                      # registers nightly/nightly-yaml
# No pull step is written here: `prefect deploy` records the folder it runs from as the flow
# runs' working directory, so the worker finds flows/nightly.py in this clone (no extra
# variable needed). Edit `folder` (where new logs arrive) and `root` (the data folder) first.
name: stylepredict
prefect-version: 3.9.4

deployments:
  - name: nightly-yaml
    entrypoint: flows/nightly.py:nightly_flow
    description: Score new logs (each file once, by content hash) with the registered model.
    tags: [stylepredict, nightly]
    parameters:
      folder: /data/incoming-logs
      root: /data/stylepredict
    schedules:
      - cron: "0 2 * * *"
        timezone: UTC
    work_pool:
      name: stylepredict

# Work-pool deployment of StylePredict's scheduled flow (the alternative to `stylepredict serve`).
#   prefect work-pool create stylepredict --type process
#   prefect deploy --all          # from the repository root
#   prefect worker start --pool stylepredict
# Paths below are examples: point `folder` at the directory where new logs arrive.
name: stylepredict
prefect-version: 3.9.4

pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $STYLEPREDICT_HOME }}"

deployments:
  - name: nightly-logs
    entrypoint: flows/nightly.py:nightly_flow
    description: Ingest new logs (each file once, by content hash), compute features, score styles.
    tags: [stylepredict, nightly]
    parameters:
      folder: /data/incoming-logs
      root: /data/stylepredict
    schedules:
      - cron: "0 2 * * *"
        timezone: UTC
    work_pool:
      name: stylepredict

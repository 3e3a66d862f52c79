# Prefect deployments of ddtune's fleet flows, for a fleet that runs Prefect workers on a work pool
# (README: "Scheduled: ddtune serve"; without a work pool, `ddtune serve` does the same in one process).
#
#   prefect work-pool create ddtune --type process
#   DDTUNE_CHECKOUT=$(pwd) DDTUNE_FLEET_DIR=/fleet/incoming DDTUNE_HOME=/srv/ddtune \
#     DDTUNE_STORE_URL=postgresql+psycopg://db/fleet prefect --no-prompt deploy --all
#   prefect worker start --pool ddtune      # on each machine that runs flows (ddtune installed there)
#
# Every machine sees the lake folder and the store at the same path and URL.
name: ddtune
prefect-version: 3.0.0

pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $DDTUNE_CHECKOUT }}"

deployments:
  - name: retune
    description: The logs that arrived since each aircraft's watermark, tuned, with drift against the last gains.
    entrypoint: flows/retune_flow.py:retune_flow
    parameters:
      source: "{{ $DDTUNE_FLEET_DIR }}"
      home: "{{ $DDTUNE_HOME }}"
      lake: "{{ $DDTUNE_HOME }}/lake"
      store_url: "{{ $DDTUNE_STORE_URL }}"
    schedules:
      - cron: "0 3 * * *"
        timezone: UTC
    work_pool:
      name: ddtune
  - name: backfill
    description: A fleet's folder of logs, each ingested once, tuned and stored; resumable.
    entrypoint: flows/backfill_flow.py:backfill_flow
    parameters:
      root: "{{ $DDTUNE_FLEET_DIR }}"
      home: "{{ $DDTUNE_HOME }}"
      lake: "{{ $DDTUNE_HOME }}/lake"
      store_url: "{{ $DDTUNE_STORE_URL }}"
    work_pool:
      name: ddtune

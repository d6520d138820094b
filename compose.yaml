# Deployment of the inspection services (filled by the deployment issue, #6).
# Until then only the Zenoh router is declared; services run in-process through `make run`.
name: countersink
services:
  zenoh-router:
    image: eclipse/zenoh:1.1.0
    command: ["--config", "/etc/zenoh/router.json5"]
    ports:
      - "7447:7447"

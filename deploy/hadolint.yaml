# hadolint settings of the deploy/ Dockerfiles (tests/deploy/test_images.py: any warning fails).
failure-threshold: warning
ignored:
  # Debian packages are pinned by the dated base image tag (debian:bookworm-YYYYMMDD-slim,
  # python:3.11.x-slim-bookworm): exact apt versions vanish from the mirrors at each point
  # release and would break the build, not make it reproducible.
  - DL3008
trustedRegistries:
  - docker.io

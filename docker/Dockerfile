# The image a CI system runs vo-harness in: Debian 12, Python 3.11, OSMesa/EGL (llvmpipe), the project.
# Build from the repository root:  docker build -f docker/Dockerfile -t vo-harness .
# Run the tests:                   docker run --rm vo-harness
# Run a scenario:                  docker run --rm -v $PWD/runs:/app/runs vo-harness \
#                                      .venv/bin/harness run scenarios/demo.yaml --out runs/demo
FROM debian:bookworm-slim

ENV DEBIAN_FRONTEND=noninteractive PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONUNBUFFERED=1
RUN apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends python3 python3-venv python3-dev ca-certificates git \
      libosmesa6 libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libglx0 libopengl0 \
      libx11-6 libxext6 libsm6 libice6 libglib2.0-0 \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /app
# Dependencies first, so that a code change does not reinstall them.
COPY pyproject.toml constraints.txt README.md ./
COPY scripts/setup.sh scripts/setup.sh
RUN mkdir -p harness terrains nav_under_test && touch harness/__init__.py terrains/__init__.py nav_under_test/__init__.py \
 && scripts/setup.sh
COPY . .
RUN scripts/setup.sh

CMD ["scripts/test.sh"]

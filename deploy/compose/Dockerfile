# One image for every slipguard service (sensor, predictor, controller, arm): the package
# installed from the repository root; the command picks the service. Build from the root:
#   docker build -f deploy/compose/Dockerfile -t slipguard .
# (docker-compose.yml in this folder does that; Dockerfile.dockerignore keeps runs/ and .git
# out of the build context.)
FROM python:3.11-slim

# The zenoh wheel and the router image (docker-compose.yml) are pinned to the same release.
ARG ZENOH_VERSION=1.10.2

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg

WORKDIR /opt/slipguard
# The dependencies first, from pyproject.toml alone: a change to the code reuses this layer.
# pybullet, onnxruntime, ... install from manylinux wheels on x86_64 (no compiler needed). The
# image has no h5py: replaying the Penn HDF5 files needs `pip install 'slipguard[data]'`.
COPY pyproject.toml README.md ./
# The core and the `sim` extra (the simulated arm); training stays on the lab's workstation.
RUN python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; print('\n'.join(p['dependencies'] + p['optional-dependencies']['sim']))" > /tmp/requirements.txt \
    && pip install -r /tmp/requirements.txt "eclipse-zenoh==${ZENOH_VERSION}"
COPY shared ./shared
COPY services ./services
RUN pip install --no-deps . \
    && useradd --system --no-create-home --home-dir /nonexistent slipguard

# The default session config: a client of the router named "router" (compose mounts the same
# file over it, so it can be edited without a rebuild).
COPY deploy/compose/client.json5 /etc/slipguard/client.json5

USER slipguard
WORKDIR /tmp
CMD ["python", "-m", "slipguard", "--help"]

# One image for every service of the stack (docker-compose.yml picks the command).
#
# BASE: the official Python slim image by default (for users with registry
# access); on machines without it, build a local base with
# `scripts/build_base_image.sh` (debootstrap) and pass
# `--build-arg BASE=safenav-base:bookworm` (compose: SAFENAV_BASE=...).
# Dependencies come from ./wheelhouse when it holds wheels (built on the host
# by `scripts/build_wheelhouse.sh`: pip inside a container may not reach the
# package index), else from the index. They are installed in their own layer,
# before the sources are copied, so a code change rebuilds only the last layers.
ARG BASE=python:3.11-slim
FROM ${BASE}
ENV PYTHONUNBUFFERED=1 MPLCONFIGDIR=/tmp/matplotlib PIP_DISABLE_PIP_VERSION_CHECK=1 VIRTUAL_ENV=/opt/venv PATH=/opt/venv/bin:$PATH NUMBA_CACHE_DIR=/opt/numba-cache
WORKDIR /app
RUN python3 -m venv /opt/venv
COPY wheelhouse/ /wheelhouse/
COPY pyproject.toml ./
RUN python3 -c 'import tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]))' > /tmp/requirements.txt \
    && if ls /wheelhouse/*.whl >/dev/null 2>&1; then \
        pip install --no-cache-dir --no-index --find-links /wheelhouse -r /tmp/requirements.txt setuptools wheel ; \
    else \
        pip install --no-cache-dir -r /tmp/requirements.txt setuptools wheel ; \
    fi && rm -rf /wheelhouse /tmp/requirements.txt
COPY README.md ./
COPY safenav safenav
COPY robot robot
COPY services services
COPY sim sim
COPY app app
RUN pip install --no-cache-dir --no-deps --no-build-isolation --no-index . && rm -rf build *.egg-info
# the filter's compiled step, built once into a cache every user of the image may read and write
RUN mkdir -p /opt/numba-cache && python -m robot.safety_filter.warmup \
    && chmod -R a+rwX /opt/numba-cache
USER nobody
CMD ["safenav", "--help"]

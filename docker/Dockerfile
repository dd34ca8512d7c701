# transrl_sumo: `docker build -f docker/Dockerfile -t transrl-sumo .` from the repository root,
# then e.g. `docker run --rm transrl-sumo simulate two-route --policy shortest --episodes 3`.
# Results written with --out go to /work: mount it, `-v "$PWD/runs:/work"`.
# The image is also a Ray node (the `ray` extra is installed): override the entrypoint,
#   head:   docker run -d --network host --shm-size=4g -v /shared/runs:/work --entrypoint ray \
#             transrl-sumo start --head --port 6379 --block
#   worker: docker run -d --network host --shm-size=4g -v /shared/runs:/work --entrypoint ray \
#             transrl-sumo start --address HEAD_IP:6379 --block
# then on the head: transrl-sumo reproduce ... --backend ray --ray-address auto --out /work/...
# (README, "Scaling out with Ray": /work must be the same shared directory on every node).
FROM python:3.11-slim-bookworm

# libsumo and the sumo binary of the eclipse-sumo wheel link against X11 and GL (their
# GUI-capable build); these are the only system libraries the wheels do not bundle.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libx11-6 libxext6 libxrender1 libgl1 \
    && rm -rf /var/lib/apt/lists/*

ENV PIP_NO_CACHE_DIR=1 \
    PYTHONUNBUFFERED=1 \
    TRANSRL_SUMO_CACHE=/var/cache/transrl_sumo

WORKDIR /opt/transrl_sumo
# CPU build of torch first, so the package's torch requirement is already met.
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0
COPY pyproject.toml README.md ./
COPY transrl_sumo ./transrl_sumo
COPY networks ./networks
# Smoke check at build time: the bundled networks are listed, built (cached in the image) and
# simulated once with the real SUMO.
RUN pip install ".[ray]" \
    && transrl-sumo networks \
    && transrl-sumo simulate two-route --policy shortest --episodes 1 \
    && mkdir -p /work && chmod -R a+rwX "$TRANSRL_SUMO_CACHE" /work

WORKDIR /work
ENTRYPOINT ["transrl-sumo"]
CMD ["--help"]

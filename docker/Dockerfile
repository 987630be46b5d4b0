# qfwall image: Debian 13 (trixie) + the packages of docker/debian-packages.txt + qfwall.
# Build from the repository root:  docker build -t qfwall -f docker/Dockerfile .
# Run the main job:                docker run --rm -v "$PWD/out:/out" qfwall
# Run anything else:               docker run --rm -it qfwall qfwall doctor
# The base is a build argument so tests can build over a local import of trixie.
ARG BASE=debian:trixie
FROM ${BASE}

ENV DEBIAN_FRONTEND=noninteractive \
    OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_btl=self,sm \
    PRTE_MCA_rmaps_default_mapping_policy=:oversubscribe \
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MPLBACKEND=Agg \
    NUMBA_CACHE_DIR=/var/cache/qfwall-numba

# The package list is read from the one file that docker/run also reads. No Recommends, as in
# the root that docker/run builds with mmdebstrap, so both have the same packages (measured:
# with Recommends the image was 5.26 GB). apt-get clean: a base without docker-clean (e.g. an
# mmdebstrap import) otherwise keeps the downloaded .deb files (measured: 0.70 GB).
COPY docker/debian-packages.txt /tmp/debian-packages.txt
RUN apt-get update \
 && sed 's/#.*//' /tmp/debian-packages.txt | xargs apt-get install -y --no-install-recommends \
 && apt-get clean && rm -rf /var/lib/apt/lists/*

COPY . /opt/qfwall
RUN pip install --no-deps --no-build-isolation --break-system-packages /opt/qfwall \
 && mkdir -p /var/cache/qfwall-numba /out \
 && qfwall --version

WORKDIR /opt/qfwall
CMD ["qfwall", "run", "demos/bar_tension.toml", "--out", "/out/bar-tension"]

# CPU image of insitu: one image, every process (api, workers, gateway, simulators) picks its command.
FROM python:3.11-slim AS build
WORKDIR /src
RUN apt-get update && apt-get install -y --no-install-recommends build-essential && rm -rf /var/lib/apt/lists/*
COPY . .
RUN python -m venv /opt/insitu \
 && /opt/insitu/bin/pip install --no-cache-dir --index-url https://download.pytorch.org/whl/cpu \
      torch==2.14.1 torchvision==0.29.1 \
 && /opt/insitu/bin/pip install --no-cache-dir . \
 && /opt/insitu/bin/pip uninstall -y opencv-python \
 && /opt/insitu/bin/pip install --no-cache-dir --force-reinstall --no-deps \
      "opencv-python-headless==$(/opt/insitu/bin/pip show opencv-python-headless | sed -n 's/^Version: //p')"

# The dashboard's browser libraries (three.js) exactly as package-lock.json pins them, served from node_modules/.
FROM node:20-slim AS web
WORKDIR /web
COPY package.json package-lock.json ./
RUN npm ci --ignore-scripts --no-audit --no-fund

FROM python:3.11-slim AS runtime
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 && rm -rf /var/lib/apt/lists/*
COPY --from=build /opt/insitu /opt/insitu
# The source tree itself, installed in place: the code finds migrations/, web/, models/ and examples/ beside it.
WORKDIR /srv/insitu
COPY . .
COPY --from=web /web/node_modules ./node_modules
RUN /opt/insitu/bin/pip install --no-cache-dir --no-deps -e .
ENV PATH=/opt/insitu/bin:$PATH \
    YOLO_OFFLINE=1 \
    INSITU_DATA_DIR=/var/lib/insitu
EXPOSE 8000
CMD ["insitu", "serve", "--host", "0.0.0.0", "--port", "8000"]

# Image for the compose deployment: the package with its pinned dependencies.
FROM python:3.11-slim
WORKDIR /app
COPY . /app
RUN pip install --no-cache-dir -c requirements/lock.txt -e . && pip install --no-cache-dir psycopg2-binary==2.9.13 asyncpg==0.32.0 boto3==1.44.5
ENV SDL_VIDEODRIVER=dummy MPLBACKEND=Agg

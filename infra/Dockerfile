# Image for the compose deployment: the package with its pinned dependencies, run as a
# non-root user (uid 10001) that owns only /data.
FROM python:3.11.11-slim-bookworm
WORKDIR /app
COPY . /app
RUN pip install --no-cache-dir -c requirements/lock.txt -e . \
 && pip install --no-cache-dir psycopg2-binary==2.9.13 asyncpg==0.32.0 boto3==1.44.5 \
 && groupadd --system --gid 10001 stylepredict \
 && useradd --system --uid 10001 --gid stylepredict --home-dir /data --shell /usr/sbin/nologin stylepredict \
 && mkdir -p /data/incoming-logs /data/stylepredict \
 && chown -R stylepredict:stylepredict /data
ENV SDL_VIDEODRIVER=dummy MPLBACKEND=Agg HOME=/data
USER 10001:10001

# One service: the imulab server with its built frontend, the database on a volume.
# Inside a container it listens on all interfaces, so it refuses to start without
# IMULAB_TOKEN (export it, or put it in .env beside this file). See docs/deployment.md.
services:
  imulab:
    build: .
    image: imulab:latest
    environment:
      IMULAB_TOKEN: ${IMULAB_TOKEN:?set IMULAB_TOKEN to the access token}
      # The rig's devices, as the container sees them (the devices: entries below).
      IMULAB_SERVO_PORT: /dev/ttyDXL
      IMULAB_IMU_PORT: /dev/ttyIMU
    ports:
      - "127.0.0.1:8000:8000"   # web app and API; publish wider only behind the token
    volumes:
      - imulab-data:/data
    # The rig's serial ports, passed through. Name them by their stable host paths; without
    # a rig, /dev/null stands in and the Rig page's "real" back-end says it is not a port.
    devices:
      - "${IMULAB_SERVO_DEVICE:-/dev/null}:/dev/ttyDXL"
      - "${IMULAB_IMU_DEVICE:-/dev/null}:/dev/ttyIMU"
    # The image's user is in the container's dialout group; add the host's dialout group id
    # if it differs (`getent group dialout` on the host), so the devices can be opened.
    group_add:
      - "${IMULAB_DIALOUT_GID:-dialout}"
    healthcheck:
      test: ["CMD", "python", "-c", "import os, urllib.request; urllib.request.urlopen(urllib.request.Request('http://127.0.0.1:8000/api/health', headers={'Authorization': 'Bearer ' + os.environ['IMULAB_TOKEN']}), timeout=3)"]
      interval: 30s
      timeout: 5s
      retries: 3
    restart: unless-stopped

volumes:
  imulab-data:

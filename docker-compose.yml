# One service: the imulab server with its frontend. Inside a container it listens on all
# interfaces, so it refuses to start without IMULAB_TOKEN (export it, or put it in .env).
services:
  imulab:
    build: .
    image: imulab:latest
    environment:
      IMULAB_TOKEN: ${IMULAB_TOKEN:?set IMULAB_TOKEN to the access token}
    ports:
      - "127.0.0.1:8000:8000"   # web app and API
    # The 3D view (viser, :8081) has no token of its own and stays inside the container
    # until it is proxied under the app.
    volumes:
      - imulab-data:/data
    # Pass the rig's serial ports through (the user in the image is in the dialout group).
    # devices:
    #   - /dev/serial/by-id/usb-ROBOTIS_U2D2-if00-port0:/dev/ttyDXL
    #   - /dev/rfcomm0:/dev/ttyIMU
    healthcheck:
      test: ["CMD", "python", "-c", "import os, urllib.request; urllib.request.urlopen(urllib.request.Request('http://127.0.0.1:8000/api/health', headers={'Authorization': 'Bearer ' + os.environ['IMULAB_TOKEN']}), timeout=3)"]
      interval: 30s
      timeout: 5s
      retries: 3
    restart: unless-stopped

volumes:
  imulab-data:

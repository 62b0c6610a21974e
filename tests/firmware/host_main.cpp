// Runs the imulab sketch on the host against simulated devices, for the tests:
//   host_main SECONDS START_US
// The MPU-9250's readings follow a known sequence (so the test can check each line's mean),
// the AK8963 has new data every 10 ms, and Serial1 takes a line every 14.7 ms as a
// 57600-baud link does. The lines the sketch writes go to stdout; for each line, stderr
// gets "line <reads before it>" so the test knows which readings it averaged.
#include <cstdlib>
#include <cstring>

#include "Arduino.h"
#include "Wire.h"

static uint32_t now_us = 0;
static uint64_t elapsed_us = 0;
static long mpu_reads = 0, mag_reads = 0;
static uint64_t last_mag_us = 0, last_line_us = 0;
static bool mag_ready = false;
static const uint64_t LINE_US = 14700;  // 85 bytes at 57600 baud

uint32_t micros() { return now_us; }
void delay(unsigned long ms) {
  now_us += ms * 1000;
  elapsed_us += ms * 1000;
}

HardwareSerial Serial(0);
HardwareSerial Serial1(1);
TwoWire Wire;

void HardwareSerial::begin(uint32_t) {}

size_t HardwareSerial::write(const char *data, size_t n) {
  if (id_ == 1) {  // the Bluetooth link: what imulab reads
    fwrite(data, 1, n, stdout);
    fprintf(stderr, "line %ld\n", mpu_reads);
    last_line_us = elapsed_us;
  }
  return n;
}

int HardwareSerial::availableForWrite() {
  return elapsed_us - last_line_us >= LINE_US ? 127 : 0;
}

// The known sequences (tests/test_firmware.py computes the same).
static int16_t accel(long k, int axis) { return (int16_t)((k * 37 + axis * 1000) % 4001 - 2000); }
static int16_t gyro(long k, int axis) { return (int16_t)(-((k * 13 + axis * 7) % 301)); }
static int16_t magnet(long m, int axis) { return (int16_t)(100 * axis - (m % 50)); }
static const int16_t TEMP = 1234;

static uint8_t mpu_byte(long k, uint8_t offset) {  // ACCEL_XOUT_H (0x3B) + offset
  int16_t v;
  if (offset < 6) v = accel(k, offset / 2);
  else if (offset < 8) v = TEMP;
  else v = gyro(k, (offset - 8) / 2);
  return offset % 2 == 0 ? (uint8_t)((uint16_t)v >> 8) : (uint8_t)(v & 0xFF);
}

uint8_t harness_read_register(uint8_t address, uint8_t reg) {
  if (address == 0x68 && reg >= 0x3B && reg < 0x3B + 14) {
    if (reg == 0x3B) ++mpu_reads;
    return mpu_byte(mpu_reads - 1, reg - 0x3B);
  }
  if (address == 0x0C) {
    if (reg == 0x02) {  // ST1
      if (elapsed_us - last_mag_us >= 10000) mag_ready = true;
      return mag_ready ? 0x01 : 0x00;
    }
    if (reg >= 0x03 && reg <= 0x08) {  // HXL … HZH: little endian
      if (reg == 0x03) ++mag_reads;
      int16_t v = magnet(mag_reads - 1, (reg - 0x03) / 2);
      return (reg - 0x03) % 2 == 0 ? (uint8_t)(v & 0xFF) : (uint8_t)((uint16_t)v >> 8);
    }
    if (reg == 0x09) {  // ST2: reading it ends the measurement
      mag_ready = false;
      last_mag_us = elapsed_us;
      return 0x10;  // BITM (16-bit), no overflow
    }
  }
  return 0;
}

void harness_write_register(uint8_t, uint8_t, uint8_t) {}

void TwoWire::beginTransmission(uint8_t address) {
  address_ = address;
  n_written_ = 0;
  pointer_set_ = false;
}

size_t TwoWire::write(uint8_t value) {
  if (n_written_ < 8) written_[n_written_++] = value;
  return 1;
}

uint8_t TwoWire::endTransmission(bool) {
  if (n_written_ >= 1) {
    pointer_ = written_[0];
    pointer_set_ = true;
  }
  for (int i = 1; i < n_written_; ++i) harness_write_register(address_, pointer_ + i - 1, written_[i]);
  return 0;
}

uint8_t TwoWire::requestFrom(uint8_t address, uint8_t count) {
  address_ = address;
  pending_ = count;
  return count;
}

int TwoWire::read() {
  if (pending_ == 0 || !pointer_set_) return -1;
  --pending_;
  return harness_read_register(address_, pointer_++);
}

#include "imulab_imu.ino"

int main(int argc, char **argv) {
  double seconds = argc > 1 ? atof(argv[1]) : 1.0;
  now_us = argc > 2 ? (uint32_t)strtoul(argv[2], nullptr, 10) : 0;
  setup();
  while (elapsed_us < (uint64_t)(seconds * 1e6)) {
    loop();
    now_us += 50;  // the loop runs about every 50 µs
    elapsed_us += 50;
  }
  fflush(stdout);
  return 0;
}

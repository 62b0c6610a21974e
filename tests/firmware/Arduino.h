// A minimal Arduino core for building the imulab sketch on the host, in the tests: time
// (micros, delay), two serial ports and the I2C bus, each backed by the test harness
// (host_main.cpp), which plays the MPU-9250, the AK8963 and a 57600-baud link.
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstdio>

uint32_t micros();
void delay(unsigned long ms);

class HardwareSerial {
 public:
  explicit HardwareSerial(int id) : id_(id) {}
  void begin(uint32_t baud);
  size_t write(const char *data, size_t n);
  int availableForWrite();

 private:
  int id_;
};

extern HardwareSerial Serial;
extern HardwareSerial Serial1;

// The host stand-in for Arduino's Wire (I2C): register reads and writes go to the harness.
#pragma once
#include "Arduino.h"

class TwoWire {
 public:
  void begin() {}
  void setClock(uint32_t) {}
  void beginTransmission(uint8_t address);
  size_t write(uint8_t value);
  uint8_t endTransmission(bool stop = true);
  uint8_t requestFrom(uint8_t address, uint8_t count);
  int read();

 private:
  uint8_t address_ = 0, pointer_ = 0, pending_ = 0;
  bool pointer_set_ = false;
  uint8_t written_[8] = {};
  int n_written_ = 0;
};

extern TwoWire Wire;

// The harness's devices: a register's value, and a register written.
uint8_t harness_read_register(uint8_t address, uint8_t reg);
void harness_write_register(uint8_t address, uint8_t reg, uint8_t value);

// imulab IMU firmware for a Teensy 3.2 with an MPU-9250 on I2C (Wire: SDA 18, SCL 19).
//
// Streams one line per sample on Serial1 (the Bluetooth module, 57600 baud) and on USB:
//   $IMU,<t_us>,<ax>,<ay>,<az>,<gx>,<gy>,<gz>,<mx>,<my>,<mz>,<temp>*<CS>\r\n
// counts as the registers give them (±2 g, ±250 °/s, AK8963 16-bit in its own axes), CS the
// XOR of the bytes between '$' and '*'. The accelerometer and gyroscope are read at 1 kHz and
// each line carries the MEAN of the readings since the previous line, so that the gyroscope's
// rates times the line interval add up to the rotation (imulab integrates them that way). The
// magnetometer (100 Hz) and the temperature are the latest readings. A line goes out whenever
// the serial port has room for it, so the line rate is the link's: ~67 lines/s at 57600 baud.

#include <Wire.h>

static const uint8_t MPU = 0x68, AK8963 = 0x0C;
static const uint32_t BAUD = 57600;

static void writeReg(uint8_t dev, uint8_t reg, uint8_t value) {
  Wire.beginTransmission(dev);
  Wire.write(reg);
  Wire.write(value);
  Wire.endTransmission();
}

static bool readRegs(uint8_t dev, uint8_t reg, uint8_t *out, uint8_t n) {
  Wire.beginTransmission(dev);
  Wire.write(reg);
  if (Wire.endTransmission(false) != 0) return false;
  if (Wire.requestFrom(dev, n) != n) return false;
  for (uint8_t i = 0; i < n; ++i) out[i] = Wire.read();
  return true;
}

static int64_t sumAcc[3], sumGyro[3];
static int32_t count = 0;
static int16_t mag[3], temp;
static uint32_t lastRead = 0;

void setup() {
  Serial.begin(BAUD);
  Serial1.begin(BAUD);
  Wire.begin();
  Wire.setClock(400000);
  writeReg(MPU, 0x6B, 0x80);  // PWR_MGMT_1: reset
  delay(100);
  writeReg(MPU, 0x6B, 0x01);  // clock from the gyro PLL
  writeReg(MPU, 0x1A, 0x03);  // CONFIG: gyro DLPF 41 Hz
  writeReg(MPU, 0x19, 0x00);  // SMPLRT_DIV: 1 kHz
  writeReg(MPU, 0x1B, 0x00);  // GYRO_CONFIG: ±250 °/s
  writeReg(MPU, 0x1C, 0x00);  // ACCEL_CONFIG: ±2 g
  writeReg(MPU, 0x1D, 0x03);  // ACCEL_CONFIG2: accel DLPF 44.8 Hz
  writeReg(MPU, 0x37, 0x02);  // INT_PIN_CFG: I2C bypass, the AK8963 on the same bus
  writeReg(AK8963, 0x0A, 0x00);  // CNTL1: power down before a mode change
  delay(10);
  writeReg(AK8963, 0x0A, 0x16);  // CNTL1: 16-bit output, continuous measurement 2 (100 Hz)
  delay(10);
}

static void sample() {
  uint8_t b[14];
  if (!readRegs(MPU, 0x3B, b, 14)) return;  // ACCEL_XOUT_H … GYRO_ZOUT_L
  for (int i = 0; i < 3; ++i) {
    sumAcc[i] += (int16_t)(b[2 * i] << 8 | b[2 * i + 1]);
    sumGyro[i] += (int16_t)(b[8 + 2 * i] << 8 | b[9 + 2 * i]);
  }
  temp = (int16_t)(b[6] << 8 | b[7]);
  ++count;
  uint8_t st1;
  if (readRegs(AK8963, 0x02, &st1, 1) && (st1 & 0x01)) {  // ST1: data ready
    uint8_t m[7];  // HXL … HZH, ST2 (reading ST2 ends the measurement)
    if (readRegs(AK8963, 0x03, m, 7) && !(m[6] & 0x08)) {  // ST2 HOFL: no overflow
      for (int i = 0; i < 3; ++i) mag[i] = (int16_t)(m[2 * i + 1] << 8 | m[2 * i]);
    }
  }
}

// The mean of n readings, rounded to the nearest count (half away from zero): a truncating
// division would bias every negative mean by up to a count.
static long meanOf(int64_t sum, int32_t n) {
  return (long)((sum >= 0 ? sum + n / 2 : sum - n / 2) / n);
}

static void sendLine() {
  char payload[96];
  int32_t n = count > 0 ? count : 1;
  int len = snprintf(payload, sizeof payload, "IMU,%lu,%ld,%ld,%ld,%ld,%ld,%ld,%d,%d,%d,%d",
                     (unsigned long)micros(), meanOf(sumAcc[0], n), meanOf(sumAcc[1], n),
                     meanOf(sumAcc[2], n), meanOf(sumGyro[0], n), meanOf(sumGyro[1], n),
                     meanOf(sumGyro[2], n), mag[0], mag[1], mag[2], temp);
  uint8_t cs = 0;
  for (int i = 0; i < len; ++i) cs ^= (uint8_t)payload[i];
  char line[112];
  int total = snprintf(line, sizeof line, "$%s*%02X\r\n", payload, cs);
  Serial1.write(line, total);
  Serial.write(line, total);
  for (int i = 0; i < 3; ++i) sumAcc[i] = sumGyro[i] = 0;
  count = 0;
}

void loop() {
  uint32_t now = micros();
  if (now - lastRead >= 1000) {  // 1 kHz
    lastRead = now;
    sample();
  }
  if (count > 0 && Serial1.availableForWrite() >= 90) sendLine();
}

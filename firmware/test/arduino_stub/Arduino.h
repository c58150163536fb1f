// Minimal host stand-in for the Arduino core: lets g++ type-check the sketch (no behaviour).
#pragma once
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define HIGH 1
#define LOW 0
#define INPUT 0
#define OUTPUT 1
#define INPUT_PULLUP 2
enum : uint8_t { A0 = 14, A1, A2, A3, A4, A5, A6, A7 };

inline void pinMode(uint8_t, uint8_t) {}
inline int digitalRead(uint8_t) { return HIGH; }
inline void digitalWrite(uint8_t, uint8_t) {}
inline void analogWrite(uint8_t, int) {}
inline int analogRead(uint8_t) { return 0; }
inline void analogReadResolution(int) {}
inline uint32_t millis() { return 0; }
inline uint32_t micros() { return 0; }
inline long random(long lo, long) { return lo; }
inline void randomSeed(unsigned long) {}

struct HardwareSerialStub {
  void begin(unsigned long) {}
  int available() { return 0; }
  int read() { return -1; }
  size_t write(const uint8_t*, size_t n) { return n; }
};
inline HardwareSerialStub Serial1;

#pragma once
#include <stdint.h>
struct Servo {
  uint8_t attach(int) { return 0; }
  void write(int) {}
};

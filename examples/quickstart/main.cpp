// Placeholder: the real quickstart example replaces this file.
#include <cstdio>

int main() {
  std::puts("quickstart pending");
  return 0;
}

#include "common.hpp"

#include <algorithm>
#include <thread>

namespace bcc {

int thread_count(int requested) {
  if (requested > 0) return requested;
  return std::max(1u, std::thread::hardware_concurrency());
}

}  // namespace bcc

// Large buffers filled once at start-up (the model's A, 71 MB for the demo,
// and the cached noise propagation, 36 MB) are first touched page by page; on
// the 2-core VM each 4 KB page fault costs microseconds in the hypervisor,
// about 17 000 of them per buffer. Where the kernel's transparent huge pages
// are in `madvise` mode (Debian's default), AdviseHugePages asks for 2 MB
// pages over the buffer's aligned interior before it is touched. A hint
// only: it never fails, and changes no byte.
#pragma once

#include <cstddef>

namespace umbra {

void AdviseHugePages(void* data, std::size_t bytes);

}  // namespace umbra

/* A measurement aid for benchmarks/fmu_parallel_libcosim.py --pool N, not part of PSE.fmu.
 *
 * libcosim's fixed-step algorithm steps its slaves on a thread pool of
 * std::thread::hardware_concurrency() - 1 threads, whatever worker count is asked for:
 * one thread on a 2-core machine, so there it steps any two slaves one after the other.
 * Preloaded into the master's process, this library makes hardware_concurrency()
 * return $PSE_HW_CONCURRENCY, so that libcosim starts that many threads minus one.
 * It removes itself from LD_PRELOAD at load, so that the processes the master starts
 * (the FMU's workers) do not inherit it.
 */
#include <stdlib.h>

__attribute__((constructor)) static void forget_preload(void) { unsetenv("LD_PRELOAD"); }

unsigned int _ZNSt6thread20hardware_concurrencyEv(void)
{
    const char *s = getenv("PSE_HW_CONCURRENCY");
    int n = s ? atoi(s) : 0;
    return n > 0 ? (unsigned int)n : 1u;
}

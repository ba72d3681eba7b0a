/* A test-only stand-in for Windows' bcryptprimitives.dll, for Wine 8 (Debian), which lacks it.
 *
 * FMPy's container DLL (Rust) imports ProcessPrng from bcryptprimitives.dll; real Windows (10
 * and later) has it, Debian's Wine 8 does not, and LoadLibrary of the container then fails
 * with error 126. Windows looks for a DLL's imports beside the executable (not beside the
 * DLL), so tests/test_closed_loop_fmu.py builds this file with mingw-w64 and puts it beside the
 * host executable. ProcessPrng(data, length) fills data with random bytes and returns TRUE; it
 * forwards to RtlGenRandom (advapi32's SystemFunction036), which Wine has. Never shipped.
 */
#include <windows.h>
BOOLEAN WINAPI SystemFunction036(PVOID buffer, ULONG length);
__declspec(dllexport) BOOL WINAPI ProcessPrng(PBYTE data, SIZE_T length)
{
    while (length) {
        ULONG chunk = length > 0x80000000u ? 0x80000000u : (ULONG)length;
        if (!SystemFunction036(data, chunk))
            return FALSE;
        data += chunk;
        length -= chunk;
    }
    return TRUE;
}

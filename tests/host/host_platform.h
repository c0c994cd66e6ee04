/* What the C test hosts share: loading a shared library on Linux (dlopen) and Windows
 * (LoadLibrary), an FMU's binary from its unzipped folder, the status check of a call,
 * and whether a libpython is in the process (from its own module list).
 * The includer defines BINARIES, the FMI version's platform folder. */
#ifndef HOST_PLATFORM_H
#define HOST_PLATFORM_H
#include <stdio.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
#include <tlhelp32.h>
typedef HMODULE Library;
static Library open_library(const char *path) { return LoadLibraryA(path); }
static void *symbol(Library lib, const char *name) { return (void *)GetProcAddress(lib, name); }
#define SUFFIX ".dll"
static int python_loaded(void) {
    HANDLE snap = CreateToolhelp32Snapshot(TH32CS_SNAPMODULE, GetCurrentProcessId());
    MODULEENTRY32 me;
    int found = 0;
    if (snap == INVALID_HANDLE_VALUE) return -1;
    me.dwSize = sizeof me;
    for (BOOL ok = Module32First(snap, &me); ok; ok = Module32Next(snap, &me))
        if (_strnicmp(me.szModule, "python", 6) == 0) found = 1;
    CloseHandle(snap);
    return found;
}
#else
#include <dlfcn.h>
typedef void *Library;
static Library open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *symbol(Library lib, const char *name) { return dlsym(lib, name); }
#define SUFFIX ".so"
static int python_loaded(void) {
    char line[4096];
    int found = 0;
    FILE *maps = fopen("/proc/self/maps", "r");
    if (!maps) return -1;
    while (fgets(line, sizeof line, maps))
        if (strstr(line, "libpython")) found = 1;
    fclose(maps);
    return found;
}
#endif

/* dir/binaries/BINARIES/id.so (or .dll) loaded, its path in path; NULL, said on stderr,
 * when it cannot be loaded */
static inline Library open_binary(const char *dir, const char *id, char *path, size_t size) {
    Library lib;
    snprintf(path, size, "%s/binaries/%s/%s%s", dir, BINARIES, id, SUFFIX);
    lib = open_library(path);
    if (!lib) fprintf(stderr, "cannot load %s\n", path);
    return lib;
}

/* return 4 from the calling function when call's status is worse than warning */
#define CHECK_STATUS(call, warning)                                                  \
    do {                                                                             \
        int s_ = (int)(call);                                                        \
        if (s_ > (int)(warning)) {                                                   \
            fprintf(stderr, "%s -> %d\n", #call, s_);                                \
            return 4;                                                                \
        }                                                                            \
    } while (0)
#endif

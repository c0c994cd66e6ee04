/* Only the FMI functions leave the binary.
 *
 * Every other function and variable of these sources is internal: a host process that has
 * already loaded a library defining the same name (libxml2's SAX1 `reference`, say) must
 * not have its definition used in place of ours. Each header of these sources wraps its
 * declarations in INTERNAL_BEGIN ... INTERNAL_END, so the definitions are hidden whatever
 * flags the sources are compiled with (the FMI functions keep their explicit default
 * visibility from FMI2_Export / FMI3_Export); the build adds -fvisibility=hidden as well.
 * Windows DLLs export only what is marked __declspec(dllexport), the FMI functions.
 */
#ifndef VISIBILITY_H
#define VISIBILITY_H

#if defined(__GNUC__) && !defined(_WIN32) && !defined(__CYGWIN__)
#define INTERNAL_BEGIN _Pragma("GCC visibility push(hidden)")
#define INTERNAL_END _Pragma("GCC visibility pop")
#else
#define INTERNAL_BEGIN
#define INTERNAL_END
#endif

#endif

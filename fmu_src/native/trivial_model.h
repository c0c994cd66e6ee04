/* The data of a trivial model: none (for the FMI call floor of the benchmark) */
#ifndef TRIVIAL_MODEL_H
#define TRIVIAL_MODEL_H
#include "visibility.h"
INTERNAL_BEGIN
typedef struct {
    int unused;
} ModelData;
INTERNAL_END
#endif

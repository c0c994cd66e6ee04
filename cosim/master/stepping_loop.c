/* The master's stepping loop in C (cosim.master.compiled): the same FMI calls, in the same
 * order, with the same arguments, on the same staging arrays as the Python loop of
 * cosim/master/loop.py, over a chunk of communication points; the recorded rows written
 * straight into rows of the recorder's structured dtype.
 *
 * Built with -ffp-contract=off: t = t0 + k*h is one multiplication and one addition, each
 * rounded, as Python computes it. At the first status above a warning (or an FMI 3.0
 * terminateSimulation) the loop stops and says which call, at which point, with which
 * status; the caller raises what the Python loop raises. */

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define STATUS_WARNING 1 /* fmi2Warning, fmi3Warning */

enum { FMI2 = 0, FMI3 = 1, FMI3_BOOL_GET = 2, FMI3_BOOL_SET = 3 }; /* cl_call.flavor */
enum { REAL = 0, INTEGER = 1, BOOLEAN = 2 };                      /* cl_column.kind */
enum { IN_EXCHANGE = 0, IN_RECORDING = 1, IN_STEP = 2 };           /* cl_loop.where */

typedef void (*cl_function)(void);
typedef int (*transfer2_t)(void *, const unsigned int *, size_t, void *);
typedef int (*transfer3_t)(void *, const unsigned int *, size_t, void *, size_t);
typedef int (*step2_t)(void *, double, double, int);
typedef int (*step3_t)(void *, double, double, bool, bool *, bool *, bool *, double *);

typedef struct {
    cl_function fn;          /* fmi2Get/Set<kind> or fmi3Get/Set<type> */
    void *instance;          /* the fmi2Component or fmi3Instance */
    const unsigned int *vrs; /* value references */
    size_t n;                /* how many */
    void *values;            /* into the kind's staging array */
    bool *buffer;            /* FMI 3.0 Booleans: n C bools */
    int32_t flavor;
    int32_t unused;
} cl_call;

typedef struct {
    cl_function fn; /* fmi2DoStep or fmi3DoStep */
    void *instance;
    int32_t fmi;    /* 2 or 3 */
    bool event, terminate, early; /* fmi3DoStep's out-arguments, kept between calls */
    double last;
} cl_step;

typedef struct {
    int32_t kind;   /* REAL, INTEGER, BOOLEAN */
    int32_t index;  /* into that kind's staging array (Real 0: time) */
    int64_t offset; /* byte offset of the field in a row */
} cl_column;

typedef struct {
    double t0, h;
    int64_t n, interval; /* points 0..n; every interval-th one recorded, and the last */
    cl_call *exchange;
    int64_t n_exchange;
    cl_call *recording;
    int64_t n_recording;
    cl_step *steps;
    int64_t n_steps;
    double *real;      /* staging arrays */
    int32_t *integer;
    int32_t *boolean;
    cl_column *columns;
    int64_t n_columns;
    char *rows;        /* rows of the recorder's dtype */
    int64_t row_size;
    int64_t rows_used;
    int64_t k;         /* the first non-OK call: point, where, which, status */
    int32_t where;
    int32_t index;
    int32_t status;
    int32_t unused;
} cl_loop;

static int transfer(const cl_call *c) {
    int status;
    size_t i;
    switch (c->flavor) {
    case FMI2:
        return ((transfer2_t)c->fn)(c->instance, c->vrs, c->n, c->values);
    case FMI3:
        return ((transfer3_t)c->fn)(c->instance, c->vrs, c->n, c->values, c->n);
    case FMI3_BOOL_GET:
        status = ((transfer3_t)c->fn)(c->instance, c->vrs, c->n, c->buffer, c->n);
        if (status > STATUS_WARNING)
            return status;
        for (i = 0; i < c->n; i++)
            ((int32_t *)c->values)[i] = c->buffer[i] ? 1 : 0;
        return status;
    default: /* FMI3_BOOL_SET */
        for (i = 0; i < c->n; i++)
            c->buffer[i] = ((const int32_t *)c->values)[i] != 0;
        return ((transfer3_t)c->fn)(c->instance, c->vrs, c->n, c->buffer, c->n);
    }
}

static int failed(cl_loop *L, int64_t k, int32_t where, int64_t index, int status) {
    L->k = k;
    L->where = where;
    L->index = (int32_t)index;
    L->status = status;
    return 1;
}

static void record_row(cl_loop *L, double t) {
    char *row = L->rows + L->rows_used * L->row_size;
    int64_t j;
    L->real[0] = t;
    for (j = 0; j < L->n_columns; j++) {
        const cl_column *c = &L->columns[j];
        if (c->kind == REAL)
            memcpy(row + c->offset, &L->real[c->index], sizeof(double));
        else if (c->kind == INTEGER)
            memcpy(row + c->offset, &L->integer[c->index], sizeof(int32_t));
        else
            row[c->offset] = L->boolean[c->index] != 0;
    }
    L->rows_used++;
}

/* Point k: the exchange, and at a recorded point the extra gets and the row. 0 or 1
 * (failed: L->k, where, index, status say how). */
int cl_head(cl_loop *L, int64_t k) {
    double t = L->t0 + (double)k * L->h;
    int64_t i;
    int status;
    for (i = 0; i < L->n_exchange; i++) {
        status = transfer(&L->exchange[i]);
        if (status > STATUS_WARNING)
            return failed(L, k, IN_EXCHANGE, i, status);
    }
    if (k % L->interval == 0 || k == L->n) {
        for (i = 0; i < L->n_recording; i++) {
            status = transfer(&L->recording[i]);
            if (status > STATUS_WARNING)
                return failed(L, k, IN_RECORDING, i, status);
        }
        record_row(L, t);
    }
    return 0;
}

static int step_all(cl_loop *L, int64_t k) {
    double t = L->t0 + (double)k * L->h;
    int64_t i;
    int status;
    for (i = 0; i < L->n_steps; i++) {
        cl_step *s = &L->steps[i];
        if (s->fmi == 2) {
            status = ((step2_t)s->fn)(s->instance, t, L->h, 1);
            if (status > STATUS_WARNING)
                return failed(L, k, IN_STEP, i, status);
        } else {
            status = ((step3_t)s->fn)(s->instance, t, L->h, true, &s->event, &s->terminate,
                                      &s->early, &s->last);
            if (status > STATUS_WARNING || s->terminate)
                return failed(L, k, IN_STEP, i, status);
        }
    }
    return 0;
}

/* The steps of point k (whose head is done), then head and steps of k+1 .. last
 * (last < n). 0 or 1 (failed, as cl_head). */
int cl_steps(cl_loop *L, int64_t k, int64_t last) {
    int64_t j;
    for (j = k; j <= last; j++) {
        if (j > k && cl_head(L, j))
            return 1;
        if (step_all(L, j))
            return 1;
    }
    return 0;
}

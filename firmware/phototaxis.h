/*
 * Relative-threshold phototaxis for the Kilobot: the one place its parameters
 * live. The twin reads the #define lines below (sim/firmware_params.py), so a
 * change here changes the real robots and the twin's robots alike.
 */
#ifndef PHOTOTAXIS_H
#define PHOTOTAXIS_H

#include <stdint.h>

/* Take a light reading on every PHOTOTAXIS_SENSE_TICKS-th kilo_ticks value
 * (kilo_ticks counts about TICKS_PER_SEC = 31 times a second: 3 gives ~10 Hz). */
#define PHOTOTAXIS_SENSE_TICKS 3

/* Reverse the pivot when a reading falls this many thousandths below the best
 * reading since the last reversal (50 = 5 %). */
#define PHOTOTAXIS_DROP_PERMILLE 50

/* LED while the program runs: RGB(r, g, b) channel levels 0..3. */
#define PHOTOTAXIS_LED_R 0
#define PHOTOTAXIS_LED_G 3
#define PHOTOTAXIS_LED_B 0

/* Pivot directions. */
#define PHOTOTAXIS_LEFT 1
#define PHOTOTAXIS_RIGHT (-1)

/* All of the program's state. The program reaches it only through `robot`,
 * so a host build can run many robots through one copy of the code by
 * pointing `robot` at each robot's state in turn. */
typedef struct {
    int16_t best;        /* best reading since the last reversal; -1 before the first */
    int8_t turn;         /* PHOTOTAXIS_LEFT or PHOTOTAXIS_RIGHT */
    uint8_t moving;      /* motors started in the direction `turn` */
    uint32_t sensed_at;  /* kilo_ticks of the last reading */
    uint32_t seen_at;    /* kilo_ticks when loop() last ran */
} phototaxis_t;

extern phototaxis_t *robot;

#endif /* PHOTOTAXIS_H */

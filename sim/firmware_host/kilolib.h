/*
 * kilolib's public API (kilo_init, kilo_start, sensors, motors, LED, clock and
 * calibration values), declared for builds of Kilobot programs outside a
 * kilolib checkout. A lab's real build uses its kilolib checkout instead; the
 * twin links these declarations against kilolib_host.c, and the AVR check
 * compiles a program against them so that a syntax or type error shows.
 */
#ifndef KILOBOT_KILOLIB_H
#define KILOBOT_KILOLIB_H

#include <stdint.h>

#include "message.h"

#define RGB(r, g, b) (((r) & 3) | (((g) & 3) << 2) | (((b) & 3) << 4))
#define TICKS_PER_SEC 31

typedef struct {
    int16_t low_gain;
    int16_t high_gain;
} distance_measurement_t;

typedef void (*message_rx_t)(message_t *, distance_measurement_t *);
typedef message_t *(*message_tx_t)(void);
typedef void (*message_tx_success_t)(void);

extern volatile uint32_t kilo_ticks;
extern volatile uint16_t kilo_tx_period;
extern uint16_t kilo_uid;
extern uint8_t kilo_turn_left;
extern uint8_t kilo_turn_right;
extern uint8_t kilo_straight_left;
extern uint8_t kilo_straight_right;
extern message_rx_t kilo_message_rx;
extern message_tx_t kilo_message_tx;
extern message_tx_success_t kilo_message_tx_success;

#ifdef __cplusplus
extern "C" {
#endif

void delay(uint16_t ms);
int16_t get_ambientlight(void);
int16_t get_voltage(void);
int16_t get_temperature(void);
void set_motors(uint8_t left, uint8_t right);
void spinup_motors(void);
void set_color(uint8_t color);
void kilo_init(void);
void kilo_start(void (*setup)(void), void (*loop)(void));

#ifdef __cplusplus
}
#endif

#endif /* KILOBOT_KILOLIB_H */

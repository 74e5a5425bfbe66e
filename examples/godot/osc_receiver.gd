# Listens for streamrec's OSC events on UDP and prints one line per message:
#     EVENT <address> <arg> <arg> ...
# Arguments: s (string), i (int32), f (float32), d (float64), big-endian as OSC has them.
# Command line (after the engine's own): --streamrec-port=9001 (default 9001) and
# --streamrec-idle=S: quit S seconds after the last message (default 0: never).
# Godot 3 has no OSC node, so the parsing is here; in a game, emit a signal instead of
# printing (see docs/LIVE.md).
extends Node

var udp := PacketPeerUDP.new()
var port := 9001
var idle := 0.0
var since_last := 0.0
var received := 0


func _ready() -> void:
	for arg in OS.get_cmdline_args():
		if arg.begins_with("--streamrec-port="):
			port = int(arg.split("=")[1])
		elif arg.begins_with("--streamrec-idle="):
			idle = float(arg.split("=")[1])
	var err := udp.listen(port, "127.0.0.1")
	if err != OK:
		printerr("cannot listen on UDP port %d (error %d)" % [port, err])
		get_tree().quit(1)
		return
	print("LISTENING %d" % port)


func _process(delta: float) -> void:
	while udp.get_available_packet_count() > 0:
		var packet := udp.get_packet()
		var line := parse_message(packet)
		if line != "":
			print(line)
			received += 1
		since_last = 0.0
	since_last += delta
	if idle > 0.0 and received > 0 and since_last > idle:
		print("DONE %d" % received)
		get_tree().quit(0)


# The OSC string at `at`: its text and the offset after its padding.
func read_string(data: PoolByteArray, at: int) -> Array:
	var end := at
	while end < data.size() and data[end] != 0:
		end += 1
	var text = ""
	if end > at:
		text = data.subarray(at, end - 1).get_string_from_utf8()
	return [text, (end + 4) - (end % 4)]


func parse_message(data: PoolByteArray) -> String:
	if data.size() < 8 or data[0] != 47:  # '/': a message (streamrec sends no bundles)
		return ""
	var address = read_string(data, 0)
	var tags = read_string(data, address[1])
	if not tags[0].begins_with(","):
		return ""
	var buf := StreamPeerBuffer.new()
	buf.data_array = data
	buf.big_endian = true
	buf.seek(tags[1])
	var out: String = "EVENT " + address[0]
	for tag in tags[0].substr(1, tags[0].length() - 1):
		if tag == "s":
			var s = read_string(data, buf.get_position())
			out += " " + s[0]
			buf.seek(s[1])
		elif tag == "i":
			out += " %d" % buf.get_32()
		elif tag == "f":
			out += " %.6f" % buf.get_float()
		elif tag == "d":
			out += " %.6f" % buf.get_double()
		else:
			return ""
	return out

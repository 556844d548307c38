"""twopoint.models.yolov2: Darknet-compatible YOLOv2 and YOLOv2-tiny, re-headed to one class.

- :mod:`.cfg`: Darknet ``.cfg`` text <-> typed sections; :mod:`.darknet`: the torch net (reorg);
- :mod:`.weights`: ``.weights`` read / write / partial; :mod:`.loss`: Darknet's region loss;
- :mod:`.decode`: boxes, scores, NMS; :mod:`.metrics`: the paper's IoU / recall / precision, COCO AP;
- :mod:`.data`: the COCO ``boxes.json`` LightningDataModule; :mod:`.module`: the LightningModule;
- :mod:`.export`: a trained module back to ``<name>.weights`` + ``<name>.cfg``;
- :mod:`.viz`: a PNG of detections against the labels.

See docs/yolov2.md.
"""
